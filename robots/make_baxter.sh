#!/usr/bin/env bash
# Regenerates robots/baxter.json from the committed URDF (fixtures/urdf/baxter.urdf, from the
# example-robot-data package; see fixtures/urdf/SOURCE): both arms and the head converted by
# `handeye import-urdf`, then a stereo section added (the URDF describes one monocular head camera;
# the simulation needs a stereo pair, an assumption stated in the file). Needs jq.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp)
cargo run --release -q -- import-urdf fixtures/urdf/baxter.urdf --base base \
  --arms right=right_hand_link,left=left_hand_link \
  --head-base base --head-tip head --camera-link head_camera_link \
  --fixture 0,0,0.1 --radius 0.04 --name baxter --out "$tmp"
jq --indent 2 '. + {stereo: {
    width: 640, height: 480, fx: 400, fy: 400, cx: 319.5, cy: 239.5,
    baseline: 0.12, matcher_window_px: 9,
    rationale: "Assumption: Baxter has one head camera (head_camera_link in its URDF); the simulation puts a stereo pair there, VGA with a 77 x 62 deg field of view and a 12 cm baseline, the left camera at the link."
  }}
  | .description = "Baxter (Rethink Robotics) from its URDF (example-robot-data): both 7-DOF arms and the 1-DOF head pan, converted by robots/make_baxter.sh (handeye import-urdf); a 4 cm ball 10 cm along each hand link z axis; a stereo pair at the head camera (an assumption: the real head has one camera)."' \
  "$tmp" > robots/baxter.json
rm -f "$tmp"
echo "wrote robots/baxter.json"
