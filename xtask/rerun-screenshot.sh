#!/usr/bin/env bash
# Screenshot of the real Rerun viewer (the native one, from rerun-sdk in
# target/rerun-venv-VERSION, installed by `cargo xtask check-rerun`) on a recording, headless:
# under Xvfb without its Composite extension, with Mesa's Vulkan software rasteriser
# (lavapipe, `WGPU_BACKEND=vulkan`). Made docs/rerun-viewer.png; not run by CI.
#
#   apt-get install xvfb mesa-vulkan-drivers libvulkan1 netpbm pngquant
#   bash xtask/rerun-screenshot.sh RECORDING.rrd OUT.png [SDK_VERSION]
#
# The viewer lays out 1600x1000 points, saves its screenshot (3200x2000 pixels here) and quits;
# the image is then halved to 1600x1000 and quantised to 64 colours.
set -euo pipefail
rrd=$1
out=$2
sdk=${3:-0.46.1}
root=$(cd "$(dirname "$0")/.." && pwd)
python=$root/target/rerun-venv-$sdk/bin/python3
[ -x "$python" ] || { echo "no $python: run cargo xtask check-rerun first" >&2; exit 1; }
display=:${DISPLAY_NUMBER:-99}
tmp=$(mktemp -d)
Xvfb "$display" -screen 0 1600x1000x24 -extension Composite >"$tmp/xvfb.log" 2>&1 &
xvfb=$!
trap 'kill "$xvfb"; rm -rf "$tmp"' EXIT
sleep 2
WGPU_BACKEND=vulkan DISPLAY=$display RERUN_ANALYTICS=0 timeout 300 \
    "$python" -m rerun_cli --bind 127.0.0.1 --port auto --window-size 1600x1000 \
    --screenshot-to "$tmp/full.png" "$rrd" >"$tmp/viewer.log" 2>&1 \
    || { cat "$tmp/viewer.log" >&2; exit 1; }
pngtopnm "$tmp/full.png" | pamscale -width 1600 | pnmtopng >"$tmp/half.png"
pngquant --force --quality 60-90 64 --output "$out" "$tmp/half.png"
ls -l "$out"
