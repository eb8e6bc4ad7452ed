# caliscope's test board (mprib/caliscope tests/sessions/charuco_calibration): 4 x 5 squares,
# white markers on black, DICT_4X4_1000, 5.4 cm squares, markers 0.75 of a square.
type: charuco
squares: [4, 5]
square: 0.054
marker: 0.0405
dictionary: DICT_4X4_1000
legacy: false
inverted: true
