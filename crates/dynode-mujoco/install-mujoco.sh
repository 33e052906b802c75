#!/usr/bin/env bash
# Installs what dynode-mujoco needs at run time and build time: the `mujoco` wheel (libmujoco and
# its C headers) and `dm-control` (the suite's cheetah.xml / walker.xml / cartpole.xml /
# reacher.xml), pinned to the versions the reference trajectories were recorded with.
#
#     bash crates/dynode-mujoco/install-mujoco.sh        # idempotent; venv in target/mujoco-venv
#
# dynode-mujoco finds this venv by itself (src/locate_common.rs); the script also prints the
# environment variables that point at it explicitly. Set DYNODE_MUJOCO_VENV to use another
# folder, PYTHON to choose the interpreter that creates it.
set -euo pipefail

MUJOCO_VERSION=4.0.1
DM_CONTROL_VERSION=1.0.52
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${DYNODE_MUJOCO_VENV:-$root/target/mujoco-venv}"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python3" ]; then
  echo "creating venv $venv"
  mkdir -p "$(dirname "$venv")"
  "$python" -m venv "$venv" || {
    echo "error: '$python -m venv' failed; on Debian/Ubuntu: apt-get install python3-venv" >&2
    exit 1
  }
fi
py="$venv/bin/python3"
have() {
  "$py" - "$MUJOCO_VERSION" "$DM_CONTROL_VERSION" <<'PY'
import sys
from importlib.metadata import version, PackageNotFoundError
try:
    ok = version("mujoco") == sys.argv[1] and version("dm-control") == sys.argv[2]
except PackageNotFoundError:
    ok = False
sys.exit(0 if ok else 1)
PY
}
if have; then
  echo "mujoco==$MUJOCO_VERSION and dm-control==$DM_CONTROL_VERSION already installed in $venv"
else
  "$py" -m pip install --quiet --disable-pip-version-check \
    "mujoco==$MUJOCO_VERSION" "dm-control==$DM_CONTROL_VERSION"
fi

mujoco_dir="$("$py" -c "import importlib.util as u; print(list(u.find_spec('mujoco').submodule_search_locations)[0])")"
dmc_dir="$("$py" -c "import importlib.util as u; print(list(u.find_spec('dm_control').submodule_search_locations)[0])")"
lib="$(ls "$mujoco_dir"/libmujoco.so.* "$mujoco_dir"/libmujoco.*.dylib 2>/dev/null | head -n1 || true)"
[ -n "$lib" ] || { echo "error: no libmujoco in $mujoco_dir" >&2; exit 1; }
[ -f "$mujoco_dir/include/mujoco/mujoco.h" ] || { echo "error: no include/mujoco/mujoco.h in $mujoco_dir" >&2; exit 1; }
[ -f "$dmc_dir/suite/cheetah.xml" ] || { echo "error: no suite/cheetah.xml in $dmc_dir" >&2; exit 1; }

echo "# dynode-mujoco finds these by itself; to point at them explicitly:"
echo "export MUJOCO_LIB=$lib"
echo "export MUJOCO_INCLUDE=$mujoco_dir/include"
echo "export DM_CONTROL_SUITE=$dmc_dir/suite"
