# A ChArUco board for an A4 or US-letter page in landscape at 100% scale: 7 x 5 squares of
# 30 mm = 210 x 150 mm, 230 x 170 mm with the default margin. Odd rows: the pattern is
# the same before and after OpenCV 4.6, so no legacy flag is needed.
type: charuco
squares: [7, 5]
square: 0.030
marker: 0.022
dictionary: DICT_5X5_100
legacy: false
inverted: false
