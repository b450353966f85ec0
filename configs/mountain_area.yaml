# Training site 4 of 4: the mountainous area (paper, "Training Datasets"; fourth row of its dataset figure).
#
# The paper's sampling recipe, the same for all four training sites:
#   - 10'000 samples per site ("We create four training datasets ... containing 10'000 samples each");
#   - camera height uniform in [1, 51] m above the mesh surface below it;
#   - start looking straight down, then rotations about the camera's x and y axes uniform in +-22.5 deg
#     and about its optical (z) axis uniform in +-180 deg;
#   - a pose is discarded unless the mesh fills the whole image (no infinite depth).
# Camera: the paper's (synthgen's default; see paper_camera.yaml), at the network's 640 x 480.
#
# Horizontal positions: the paper samples "within the extent of the mesh area"; the published blearn
# config of this site used a box of x 0..1400 m, y 0..1000 m. synthgen samples within
# the mesh's own bounding box, so export or crop the mesh to the area you want.
#
# Usage: synthgen render --config configs/mountain_area.yaml --mesh mountain.obj --out data/mountain
n: 10000
altitude: [1.0, 51.0]
tilt: 22.5
yaw: 180.0
width: 640
height: 480
