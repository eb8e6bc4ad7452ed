# OpenCV's sample chessboard (samples/data/left01..14.jpg): 9 x 6 inner corners, 25 mm squares.
type: chessboard
squares: [9, 6]   # inner corners along x and y
square: 0.025
