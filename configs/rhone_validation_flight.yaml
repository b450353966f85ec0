# The Rhône glacier validation flight: a DJI M600 carrying the hand-held rig's camera and radar over
# the glacier (paper, "Validation Datasets"). Render this to get synthetic frames that look like that
# flight: a narrower attitude range and the flight's lens, rather than the training recipe.
#
# Source: the published blearn config for the Rhône glacier (config_rhone.yml in
# github.com/ethz-asl/radarmeetsvision, the paper's code); the paper's text does not list these:
#   - rotations about the camera's x and y axes within +-0.1745 rad = +-10 deg (a level multicopter
#     flight), about the optical axis +-180 deg;
#   - height 1..51 m above the surface, 2000 samples;
#   - a 3.5 mm lens on a 4.96 x 3.72 mm sensor at 640 x 480 (the paper's rig photo says "3.6 mm lense"):
#       fx = fy = 3.5 mm / 4.96 mm * 640 px = 3.5 mm / 3.72 mm * 480 px = 451.6129 px (square pixels)
#       cx = (640 - 1) / 2, cy = (480 - 1) / 2 (image centre, OpenCV pixel-centre convention).
# fx..cy are pixels at 640 x 480: if you change --width/--height, scale them with it.
#
# Usage: synthgen render --config configs/rhone_validation_flight.yaml --mesh rhone.obj --out data/rhone_val
n: 2000
altitude: [1.0, 51.0]
tilt: 10.0
yaw: 180.0
width: 640
height: 480
fx: 451.6129032258064
fy: 451.6129032258064
cx: 319.5
cy: 239.5
