#!/usr/bin/env bash
# `cargo xtask slurm-test DYNODE`: Figure 8 through a real single-node Slurm (cluster.sh), end
# to end, with the `dynode` binary DYNODE:
#  1. installs slurm-wlm and munge if missing (a loud SKIPPED line and exit 0 where they cannot
#     be installed), starts the cluster (idempotent);
#  2. runs the tiny profile (tiny-fig8.ron) locally: `dynode reproduce fig8 --config ...`;
#  3. writes the same reproduction's Slurm script (`reproduce fig8 --slurm`), submits it with
#     `bash`, waits for the aggregation job and compares the report byte for byte with the
#     local one (agents.md, agents.csv, fig8.png, config.ron; not timing.txt, which holds the
#     wall-clock time);
#  4. deletes one run's directory and submits again: only that run is rerun (the others keep
#     their summaries untouched), and the report is again the local one;
#  5. measures one array task's command (elapsed, max RSS) with /usr/bin/time -v;
#  6. stops the cluster.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
dynode="$(realpath "$1")"
config="$here/tiny-fig8.ron"
cluster=/tmp/dynode-slurm-cluster
work="$(mktemp -d /tmp/dynode-slurm-test.XXXXXX)"
t0=$SECONDS
say() { printf 'slurm-test [%3d s] %s\n' "$((SECONDS - t0))" "$*"; }
fail() { say "FAILED: $*"; exit 1; }

set +e
bash "$here/cluster.sh" install
rc=$?
set -e
if [ "$rc" = 3 ]; then
  echo "################################################################"
  echo "SKIPPED: cargo xtask slurm-test: slurm-wlm and munge cannot be installed here"
  echo "################################################################"
  rm -rf "$work"
  exit 0
fi
[ "$rc" = 0 ] || exit "$rc"
cleanup() {
  bash "$here/cluster.sh" stop "$cluster" || true
  rm -rf "$work" "$cluster"
}
trap cleanup EXIT
bash "$here/cluster.sh" start "$cluster"
export SLURM_CONF="$cluster/slurm.conf"
say "$(sinfo -h -o 'partition %P: %D node(s) %t, %c CPUs')"

say "local run: dynode reproduce fig8 --config $config"
"$dynode" reproduce fig8 --config "$config" --out "$work/local" --jobs 2 --quiet >/dev/null

# Waits for job $1 (and so the array it depends on) to leave the queue; fails on a dependency
# that can never be satisfied (a failed array task) or after 10 minutes.
wait_job() {
  for _ in $(seq 600); do
    line="$(squeue -h -j "$1" -o '%T %r' 2>/dev/null || true)"
    [ -z "$line" ] && break
    case "$line" in *DependencyNeverSatisfied*)
      tail -n 30 "$work"/slurm/slurm/*.log >&2 || true
      fail "job $1: $line (an array task failed; logs above)";;
    esac
    sleep 1
  done
  state="$(scontrol show job "$1" 2>/dev/null | grep -o 'JobState=[A-Z]*' || true)"
  [ "$state" = JobState=COMPLETED ] || {
    tail -n 30 "$work"/slurm/slurm/*.log >&2 || true
    fail "job $1 ended with ${state:-an unknown state}"
  }
}

# Submits $work/submit.sh, waits for its aggregation job, checks the report; prints the runs
# submitted.
submit() {
  "$dynode" reproduce fig8 --config "$config" --out "$work/slurm" --slurm "$work/submit.sh" \
    >/dev/null
  (cd "$work" && bash submit.sh) >"$work/submit.out"
  sed 's/^/  sbatch: /' "$work/submit.out"
  job="$(sed -n 's/^submitted aggregation job //p' "$work/submit.out")"
  [ -n "$job" ] || fail "no aggregation job submitted"
  wait_job "$job"
  for f in agents.md agents.csv fig8.png config.ron; do
    cmp "$work/local/$f" "$work/slurm/$f" || fail "$f differs from the local run's"
  done
  say "aggregation job $job done; agents.md, agents.csv, fig8.png, config.ron identical to the local run's (timing.txt not compared)"
}

say "Slurm: dynode reproduce fig8 --slurm, then bash submit.sh"
submit
grep -q '^submitted job array .*: runs 0,1,2$' "$work/submit.out" || fail "expected runs 0,1,2"

runs="$work/slurm/runs/cartpole-swingup"
keep=("$runs/sac/seed0/summary.json" "$runs/mve-sac/seed0/summary.json")
before="$(stat -c '%Y %s' "${keep[@]}")"
say "deleting $runs/dynode-sac/seed0 (as if its task had failed), submitting again"
rm -rf "$runs/dynode-sac/seed0"
submit
grep -q '^submitted job array .*: runs 2$' "$work/submit.out" || fail "expected only run 2 resubmitted"
[ "$before" = "$(stat -c '%Y %s' "${keep[@]}")" ] || fail "finished runs were rewritten"
say "only the missing run (index 2, dynode-sac seed0) ran again; the others were untouched"

say "cost of one array task's command (/usr/bin/time -v dynode train-agent --index I --jobs 1):"
for i in 0 1 2; do
  /usr/bin/time -v -o "$work/time$i" "$dynode" train-agent --config "$work/slurm/config.ron" \
    --out "$work/timed" --index "$i" --jobs 1 --quiet >/dev/null 2>&1
  wall="$(sed -n 's/.*Elapsed (wall clock) time (h:mm:ss or m:ss): //p' "$work/time$i")"
  rss="$(sed -n 's/.*Maximum resident set size (kbytes): //p' "$work/time$i")"
  say "  run $i ($(sed -n "$((i + 1))p" <<<$'sac\nmve-sac\ndynode-sac')): elapsed $wall, max RSS $((rss / 1024)) MiB"
done
say "PASSED (1 passed, 0 failed)"
