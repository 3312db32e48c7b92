# @package perception.detector
# No sim state: table-plane subtraction on depth, contours, minAreaRect; drug identity from label colour + size.
name: depth
