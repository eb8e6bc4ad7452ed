# The board in OpenCV's ChArUco sample photo (samples/data/choriginal.jpg): 5 x 7 squares,
# 40 mm squares, 20 mm markers, DICT_6X6_250.
type: charuco
squares: [5, 7]
square: 0.040
marker: 0.020
dictionary: DICT_6X6_250
legacy: false
inverted: false
