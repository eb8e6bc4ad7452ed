# A larger ChArUco board for an A3 page in landscape (11 x 8 squares of 32 mm = 352 x 256 mm):
# more corners per view and better accuracy at 1-3 m. It has an even number of rows, so a
# board printed with OpenCV older than 4.6 needs legacy: true.
type: charuco
squares: [11, 8]
square: 0.032
marker: 0.024
dictionary: DICT_5X5_100
legacy: false
inverted: false
