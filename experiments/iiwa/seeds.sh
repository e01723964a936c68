#!/bin/sh
# Runs SEEDS seeds of a virtual iiwa experiment over the real socket
# protocol, JOBS at a time; each seed starts its own `psearch iiwa-sim` on
# its own ports. Prints, per seed, the first rollout that caught (or -), the
# rollouts recorded, the faults (redone by resume) and the closest miss.
#
#   experiments/iiwa/seeds.sh CONFIG [SEEDS] [ROLLOUTS] [JOBS] [OUT] [PSEARCH] [--set KEY=VALUE]...
#
# FIRST_SEED=K runs seeds K .. K + SEEDS - 1 (default 0), e.g. to add seeds to an OUT.
set -eu
CFG=$1
SEEDS=${2:-10}
ROLLOUTS=${3:-100}
JOBS=${4:-2}
OUT=${5:-out/iiwa-seeds}
PSEARCH=${6:-target/release/psearch}
shift $(( $# < 6 ? $# : 6 ))
mkdir -p "$OUT"
# A fault (lateness, a stopped servo, ...) stops a run with exit 1 and
# summary.json "status": "faulted"; the seed then restarts its virtual robot
# (psearch's `end` ended it, as on the real server) and resumes, which redoes
# the faulted rollout, at most MAX_RESUMES (default 20) times.
# How often a virtual robot's log says it listens (0 before the log exists).
listening() {
  n=$(grep -c 'KST server on' "$1" 2>/dev/null) || true
  echo "${n:-0}"
}
# Starts seed $2's virtual robot on port $1 and prints its pid once it
# says it listens (at most 10 s).
sim_up() {
  before=$(listening "$OUT/sim-$2.log")
  "$PSEARCH" iiwa-sim --config "$CFG" --listen 127.0.0.1:$1 --camera 127.0.0.1:$(($1 + 1)) \
    > /dev/null 2>> "$OUT/sim-$2.log" &
  pid=$!
  i=0
  while [ "$(listening "$OUT/sim-$2.log")" -le "$before" ] && [ $i -lt 100 ]; do
    sleep 0.1; i=$((i + 1))
  done
  echo $pid
}
# Stops a virtual robot and waits until it has gone (its port is free).
sim_down() {
  kill "$1" 2>/dev/null || true
  while kill -0 "$1" 2>/dev/null; do sleep 0.1; done
}
one() {
  seed=$1; shift
  port=$((32000 + 10 * seed))
  sim=$(sim_up $port $seed)
  "$PSEARCH" run "$CFG" --out "$OUT/seed-$seed" --yes --set seed=$seed --set rollouts=$ROLLOUTS \
    --set "task.address=\"127.0.0.1:$port\"" \
    --set "task.reward.listen=\"127.0.0.1:$((port + 2))\"" \
    --set "task.reward.announce=\"127.0.0.1:$((port + 1))\"" "$@" \
    > "$OUT/run-$seed.log" 2>&1 || true
  sim_down $sim
  resumes=0
  while grep -q '"status": *"faulted"' "$OUT/seed-$seed/summary.json" 2>/dev/null \
    && [ $resumes -lt "${MAX_RESUMES:-20}" ]; do
    resumes=$((resumes + 1))
    sim=$(sim_up $port $seed)
    "$PSEARCH" resume "$OUT/seed-$seed" --yes >> "$OUT/run-$seed.log" 2>&1 || true
    sim_down $sim
  done
}
start=$(date +%s)
FIRST=${FIRST_SEED:-0}
seed=$FIRST
LAST=$((FIRST + SEEDS))
while [ $seed -lt "$LAST" ]; do
  n=0
  while [ $n -lt "$JOBS" ] && [ $seed -lt "$LAST" ]; do
    one $seed "$@" &
    seed=$((seed + 1)); n=$((n + 1))
  done
  wait
done
echo "wall time: $(( $(date +%s) - start )) s"
python3 - "$OUT" "$FIRST" "$LAST" <<'PY'
import json, os, sys
out, lo, hi = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
caught = 0
print("| seed | first catch (rollout) | rollouts | refused | faults (by reason) | best d (mm) | status |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for s in range(lo, hi):
    path = os.path.join(out, f"seed-{s}", "journal.jsonl")
    recs = [json.loads(l) for l in open(path)] if os.path.exists(path) else []
    rows = [r for r in recs if r.get("kind") == "rollout"]
    faults = [r for r in recs if r.get("kind") == "fault"]
    by = {}
    for f in faults:
        by[f["reason"]] = by.get(f["reason"], 0) + 1
    first = next((r["index"] for r in rows if r.get("success")), None)
    refused = sum(1 for r in rows if r["measurement"].get("status") == "refused")
    ds = [abs(r["measurement"]["d_mm"]) for r in rows if "d_mm" in r["measurement"]]
    try:
        status = json.load(open(os.path.join(out, f"seed-{s}", "summary.json")))["status"]
    except (OSError, ValueError, KeyError):
        status = "?"
    caught += first is not None
    why = ", ".join(f"{k} {v}" for k, v in sorted(by.items())) or "0"
    best = f"{min(ds):.1f}" if ds else "-"
    print(f"| {s} | {'-' if first is None else first} | {len(rows)} | {refused} | {why} | {best} | {status} |")
print(f"caught in {caught} of {hi - lo} seeds")
PY
