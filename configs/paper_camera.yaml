# The paper's camera, spelled out: what synthgen uses when no intrinsics are given.
#
# Source: the camera the paper matches its renders to ("We match the camera intrinsics to the
# intrinsics of the camera used in the experiments"), a FLIR Firefly S on the hand-held rig, whose
# 1280 x 960 images are binned to the network's 640 x 480 input ("exactly being four times larger than
# the final input resolution"). The published blearn configs of the training sites give it as a
# 4.143903289 mm lens on a 4.968 x 3.726 mm sensor; synthgen rounds the lens to 4.1439 mm (0.0004 px):
#   fx = fy = 4.1439 mm / 4.968 mm * 640 px = 4.1439 mm / 3.726 mm * 480 px = 533.8357 px
#   cx = (640 - 1) / 2, cy = (480 - 1) / 2: the image centre in OpenCV's pixel-centre convention
#   (Blender's unshifted principal point).
#
# These are pixels at 640 x 480: if you change --width/--height, scale fx, fy, cx and cy with them, or
# leave them out (the built-in default is this camera at any resolution), or use --camera with a
# calibration file, which scales for you.
#
# Usage: synthgen render --config configs/paper_camera.yaml --mesh site.obj --n 1000 --out data/site
width: 640
height: 480
fx: 533.8357487922706
fy: 533.8357487922706
cx: 319.5
cy: 239.5
