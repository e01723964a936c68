"""pycma driving `psearch eval`: CMA-ES on any psearch config's task.

    cargo build --release
    pip install cma
    python3 experiments/cma-es/pycma_eval.py experiments/fig3/correlated-updating.toml --budget 1200 --seed 1

One `psearch eval` process serves the whole run over a pipe: each
generation's population is written as JSON lines and its returns read back
(evaluated in parallel for a simulated task). CMA-ES minimizes, so it is
given -return. sigma_0 = sqrt(trace(Sigma_0) / n) of the config's explorer,
x_0 = the policy's initial theta (both from `psearch eval --initial`).
"""

import argparse
import json
import math
import subprocess

import cma


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("config")
    ap.add_argument("--budget", type=int, default=1200, help="evaluations")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--psearch", default="target/release/psearch")
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE for psearch")
    args = ap.parse_args()

    sets = [a for kv in args.set for a in ("--set", kv)]
    init = json.loads(subprocess.run(
        [args.psearch, "eval", args.config, "--initial", *sets],
        check=True, capture_output=True, text=True).stdout)
    x0 = init["theta"]
    n = len(x0)
    sigma0 = math.sqrt(sum(init["sigma0"][i][i] for i in range(n)) / n)

    proc = subprocess.Popen([args.psearch, "eval", args.config, *sets],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def returns(population):
        for x in population:
            proc.stdin.write(json.dumps(list(map(float, x))) + "\n")
        proc.stdin.flush()
        out = [json.loads(proc.stdout.readline()) for _ in population]
        for o in out:
            if "error" in o:
                raise SystemExit(f"psearch eval: line {o['line']}: {o['error']}")
        return [o["return"] for o in out]

    es = cma.CMAEvolutionStrategy(x0, sigma0, {"seed": args.seed, "verbose": -9})
    used, best = 0, -math.inf
    while used < args.budget:
        xs = es.ask()
        rs = returns(xs)
        es.tell(xs, [-r for r in rs])
        used += len(xs)
        best = max(best, max(rs))
        print(f"{used},{max(rs):.6f},{best:.6f}")
    print(f"final mean: return {returns([es.mean])[0]:.6f}")
    proc.stdin.close()
    proc.wait()


if __name__ == "__main__":
    main()
