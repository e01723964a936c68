#!/bin/sh
# A soak of the servo loop's timing: ROLLOUTS rollouts of the virtual
# experiment against `psearch iiwa-sim` (the real server's behaviour), with
# the other core kept busy by a shell loop, at the default lateness limit.
# A fault stops the run (exit 1, summary.json "faulted"); the soak then
# restarts the virtual robot and resumes (redoing the faulted rollout) until
# ROLLOUTS rollouts are recorded or 20 resumes. Prints the rollouts, the
# faults by reason (lateness is "late") and the send jitter.
#
#   experiments/iiwa/soak.sh [PSEARCH] [ROLLOUTS] [PORT]
set -eu
PSEARCH=${1:-target/release/psearch}
ROLLOUTS=${2:-20}
PORT=${3:-31001}
CAM=$((PORT + 1))
REW=$((PORT + 2))
CFG=experiments/iiwa/ball-in-cup-virtual.toml
OUT=$(mktemp -d)
SIM=
sim_up() {
  "$PSEARCH" iiwa-sim --config "$CFG" --listen 127.0.0.1:$PORT --camera 127.0.0.1:$CAM &
  SIM=$!
  sleep 1
}
sh -c 'while :; do :; done' &
BUSY=$!
trap 'kill $BUSY 2>/dev/null || true; if [ -n "$SIM" ]; then kill $SIM 2>/dev/null || true; fi' EXIT
sim_up
"$PSEARCH" run "$CFG" --out "$OUT/run" --yes \
  --set rollouts=$ROLLOUTS --set stop_after_successes=1000 \
  --set "task.address=\"127.0.0.1:$PORT\"" \
  --set "task.reward.listen=\"127.0.0.1:$REW\"" \
  --set "task.reward.announce=\"127.0.0.1:$CAM\"" > "$OUT/stdout" 2> "$OUT/stderr" || true
kill $SIM 2>/dev/null || true
resumes=0
while grep -q '"status": *"faulted"' "$OUT/run/summary.json" 2>/dev/null && [ $resumes -lt 20 ]; do
  resumes=$((resumes + 1))
  sim_up
  "$PSEARCH" resume "$OUT/run" --yes >> "$OUT/stdout" 2>> "$OUT/stderr" || true
  kill $SIM 2>/dev/null || true
done
python3 - "$OUT/run" <<'PY'
import json, sys, os
run = sys.argv[1]
path = os.path.join(run, "journal.jsonl")
recs = [json.loads(l) for l in open(path)] if os.path.exists(path) else []
rows = [r for r in recs if r.get("kind") == "rollout"]
faults = {}
for f in (r for r in recs if r.get("kind") == "fault"):
    faults[f["reason"]] = faults.get(f["reason"], 0) + 1
# A rollout the gate refused never streamed: it has no servo record.
servos = [r.get("measurement", {}).get("servo") for r in rows]
jit = [s["send_lateness_ms"] for s in servos if isinstance(s, dict) and "send_lateness_ms" in s]
status = {}
for r in rows:
    s = r.get("measurement", {}).get("status", "?")
    status[s] = status.get(s, 0) + 1
print(f"rollouts {len(rows)}, status {status}, faults {faults}, lost to lateness {faults.get('late', 0)}")
if jit:
    print("send lateness p50 max %.3f ms, p99 max %.3f ms, max %.3f ms" % (
        max(j["p50"] for j in jit), max(j["p99"] for j in jit), max(j["max"] for j in jit)))
PY
echo "run folder: $OUT/run"
