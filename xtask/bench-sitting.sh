#!/usr/bin/env bash
# One benchmark sitting for docs/results.md (issue 16's protocol), end to end, so that a sitting
# on a new machine is one command and every sitting runs the same steps:
#   - the machine (`lscpu`, the SIMD level the dispatch picks, the FMA peak the bench measures);
#   - release `xtask` binaries built once and copied aside (this checkout, and optionally a base
#     commit built in a temporary worktree with its own target directory), so every round runs
#     fixed builds;
#   - ROUNDS rounds, each on core 0 (`taskset -c 0`, core 1 left idle), of: dynode at the
#     detected SIMD level, at `DYNODE_SIMD=avx2` (when the machine has AVX-512) and at
#     `DYNODE_SIMD=baseline`; the base build; JAX `jit` pinned, pinned with XLA on one thread,
#     and on every core; PyTorch with 1 thread pinned and with 2 threads;
#   - `--threads 2` once on the training workloads;
#   - summary.md: per configuration and workload, the best and median steps/s over the rounds.
# Every command's output is kept under OUT (default target/bench-sitting/<UTC time>).
# Pause everything else on the machine while it runs: these figures are compared as ratios
# within one sitting (docs/results.md).
#
# Usage: xtask/bench-sitting.sh [--rounds N] [--secs S] [--base COMMIT] [--out DIR]
#                               [--install-peers] [--no-peers]
#   --base COMMIT    also bench COMMIT's xtask (issue 16's "today" is 9019125)
#   --install-peers  make target/peers-venv with jax, optax and torch from PyPI when it is missing
#   --no-peers       dynode only
#   --secs S         seconds per dynode workload (the peers' scripts time 4 s each, fixed)
# Needs: cargo, git, python3, taskset (util-linux). A round takes ~(4 x SECS + 5) s per dynode
# configuration and ~35 s per peer run (one round at --secs 1 with the peers: 3.5 min in all),
# plus the builds (a cold release build of xtask is several minutes; the base's as much again).
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
ROUNDS=2
SECS=3
BASE=""
OUT=""
INSTALL_PEERS=0
PEERS=1
WORKLOADS=(nn_onestep_b128 dynode_euler_h20_b64 dynode_rk4_h7_b64 sac_update_b128_h256)
THREADED=(dynode_euler_h20_b64 sac_update_b128_h256)

while [[ $# -gt 0 ]]; do
    case "$1" in
        --rounds) ROUNDS="${2:?--rounds needs a value}"; shift 2 ;;
        --secs) SECS="${2:?--secs needs a value}"; shift 2 ;;
        --base) BASE="${2:?--base needs a commit}"; shift 2 ;;
        --out) OUT="${2:?--out needs a directory}"; shift 2 ;;
        --install-peers) INSTALL_PEERS=1; shift ;;
        --no-peers) PEERS=0; shift ;;
        -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
        *) echo "bench-sitting: unknown argument '$1' (--help lists them)" >&2; exit 2 ;;
    esac
done
[[ "$ROUNDS" =~ ^[1-9][0-9]*$ ]] || { echo "bench-sitting: --rounds must be a positive integer, got '$ROUNDS'" >&2; exit 2; }
[[ "$SECS" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "bench-sitting: --secs must be a number of seconds, got '$SECS'" >&2; exit 2; }
command -v taskset >/dev/null || { echo "bench-sitting: taskset not found (util-linux)" >&2; exit 2; }
OUT="${OUT:-$ROOT/target/bench-sitting/$(date -u +%Y%m%dT%H%M%SZ)}"
mkdir -p "$OUT/bin"
echo "bench-sitting: output in $OUT"

# The machine, as docs/results.md names it.
{
    echo "date: $(date -u +%FT%TZ)"
    echo "commit: $(git -C "$ROOT" rev-parse HEAD)$(git -C "$ROOT" diff --quiet || echo ' (with uncommitted changes)')"
    echo "base: ${BASE:-none}"
    echo "rounds: $ROUNDS, secs: $SECS"
    echo
    lscpu
} > "$OUT/machine.txt"

# Fixed builds, copied aside.
(cd "$ROOT" && cargo build --release --locked -p xtask)
cp "${CARGO_TARGET_DIR:-$ROOT/target}/release/xtask" "$OUT/bin/xtask-new"
if [[ -n "$BASE" ]]; then
    BASE_SHA="$(git -C "$ROOT" rev-parse --verify "$BASE^{commit}")"
    TMP="$(mktemp -d)"
    TREE="$TMP/dynode-base"
    git -C "$ROOT" worktree add --quiet --detach "$TREE" "$BASE_SHA"
    trap 'git -C "$ROOT" worktree remove --force "$TREE" 2>/dev/null || true; rm -rf "$TMP"' EXIT
    (cd "$TREE" && CARGO_TARGET_DIR="$ROOT/target/bench-sitting/target-base" cargo build --release --locked -p xtask)
    cp "$ROOT/target/bench-sitting/target-base/release/xtask" "$OUT/bin/xtask-base"
fi

# The peers' interpreter: target/peers-venv when it exists (or is asked for), else python3.
PY=python3
if [[ $PEERS -eq 1 ]]; then
    VENV="$ROOT/target/peers-venv"
    if [[ ! -x "$VENV/bin/python3" && $INSTALL_PEERS -eq 1 ]]; then
        python3 -m venv "$VENV"
        "$VENV/bin/pip" install --quiet jax optax torch
    fi
    [[ -x "$VENV/bin/python3" ]] && PY="$VENV/bin/python3"
    "$PY" -c 'import jax, optax, torch' 2>/dev/null || {
        echo "bench-sitting: $PY lacks jax, optax or torch: pass --install-peers, or --no-peers" >&2
        exit 2
    }
    "$PY" -c 'import jax, torch; print("jax", jax.__version__); print("torch", torch.__version__)' >> "$OUT/machine.txt"
fi

LEVEL="$(env -u DYNODE_SIMD "$OUT/bin/xtask-new" bench --secs 0.05 nn_onestep_b128 | sed -n 's/.*kernels at SIMD level \([a-z0-9]*\).*/\1/p' | awk 'NR == 1')"
[[ -n "$LEVEL" ]] || { echo "bench-sitting: the bench did not print its SIMD level" >&2; exit 1; }
echo "simd level (detected): $LEVEL" >> "$OUT/machine.txt"

# run NAME CMD...: one configuration of one round, its output in round-R/NAME.txt.
run() {
    local name="$1"; shift
    echo "  $name"
    "$@" > "$DIR/$name.txt" 2> "$DIR/$name.stderr" || {
        echo "bench-sitting: '$name' failed; see $DIR/$name.stderr" >&2
        exit 1
    }
}
# bench NAME XTASK [LEVEL]: the workloads on core 0, dispatch capped at LEVEL (else detected).
bench() {
    local name="$1" xtask="$2" level="${3:-}"
    local simd=(-u DYNODE_SIMD)
    [[ -n "$level" ]] && simd=("DYNODE_SIMD=$level")
    run "$name" env "${simd[@]}" taskset -c 0 "$xtask" bench --secs "$SECS" "${WORKLOADS[@]}"
}
PEERS_DIR="$ROOT/xtask/bench-peers"
for r in $(seq 1 "$ROUNDS"); do
    DIR="$OUT/round-$r"
    mkdir -p "$DIR"
    echo "round $r of $ROUNDS ($(date -u +%TZ))"
    bench "dynode-$LEVEL" "$OUT/bin/xtask-new"
    if [[ "$LEVEL" == avx512 ]]; then
        bench dynode-avx2 "$OUT/bin/xtask-new" avx2
    fi
    bench dynode-baseline "$OUT/bin/xtask-new" baseline
    if [[ -n "$BASE" ]]; then
        bench base "$OUT/bin/xtask-base"
    fi
    if [[ $PEERS -eq 1 ]]; then
        run jax-1core taskset -c 0 "$PY" "$PEERS_DIR/jax_reference.py"
        run jax-1core-1thread env XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" taskset -c 0 "$PY" "$PEERS_DIR/jax_reference.py"
        run jax-all-cores "$PY" "$PEERS_DIR/jax_reference.py"
        run torch-1thread env OMP_NUM_THREADS=1 taskset -c 0 "$PY" "$PEERS_DIR/torch_reference.py" 1
        run torch-2threads env OMP_NUM_THREADS=2 "$PY" "$PEERS_DIR/torch_reference.py" 2
    fi
done
DIR="$OUT/threads-2"
mkdir -p "$DIR"
echo "--threads 2 ($(date -u +%TZ))"
run "dynode-$LEVEL-threads2" env -u DYNODE_SIMD "$OUT/bin/xtask-new" bench --secs "$SECS" --threads 2 "${THREADED[@]}"

# summary.md: best and median of each configuration's `<workload> <steps/s>` lines.
python3 - "$OUT" "$LEVEL" "${WORKLOADS[@]}" <<'EOF'
import pathlib, statistics, sys
out, level, workloads = pathlib.Path(sys.argv[1]), sys.argv[2], sys.argv[3:]
runs = {}
for f in sorted(out.glob("*/*.txt")):
    for line in f.read_text().splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] in workloads:
            runs.setdefault(f.stem, {}).setdefault(parts[0], []).append(float(parts[1]))
configs = sorted(runs, key=lambda c: (not c.startswith("dynode"), c))
machine = (out / "machine.txt").read_text()
named = [l for l in machine.splitlines()
         if l.startswith(("date:", "commit:", "base:", "rounds:", "Model name:", "CPU family:", "Model:",
                          "CPU(s):", "simd level", "jax ", "torch "))]
lines = [f"# Bench sitting {out.name}", ""] + [f"    {l}" for l in named] + ["",
         "Steps/s, best (median) over the rounds; machine in machine.txt, every output beside it.", "",
         "| workload | " + " | ".join(configs) + " |", "|---|" + "---|" * len(configs)]
for w in workloads:
    cells = []
    for c in configs:
        v = runs[c].get(w, [])
        cells.append(f"{max(v):.1f} ({statistics.median(v):.1f})" if v else "—")
    lines.append(f"| {w} | " + " | ".join(cells) + " |")
peaks = [l for f in sorted(out.glob("round-*/dynode-*.txt")) for l in f.read_text().splitlines()
         if l.startswith("# machine:")]
lines += ["", "The bench's machine lines:", ""] + [f"    {l}" for l in sorted(set(peaks))]
detected = out / "round-1" / f"dynode-{level}.txt"
details = [l for l in detected.read_text().splitlines() if l.startswith("# ") and not l.startswith("# machine:")]
lines += ["", f"The bench's details (fractions of the peak among them), round 1, dynode-{level}:", ""]
lines += [f"    {l}" for l in details]
(out / "summary.md").write_text("\n".join(lines) + "\n")
print("\n".join(lines))
EOF
