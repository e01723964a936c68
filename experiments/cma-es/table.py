"""Prints experiments/cma-es/README.md's updater x explorer table from the committed
summary.csv files (run from the repository root)."""

import csv

E = "experiments/"
FIG3 = {}
for path in [E + "fig3/results/summary.csv", E + "pi2-vs-power/results/summary.csv",
             E + "cma-es/results/fig3/summary.csv"]:
    for row in csv.DictReader(open(path)):
        FIG3[row["name"]] = row
FIG7 = {}
for path in [E + "fig7/results/summary.csv", E + "pi2-vs-power-ball-in-cup/results/summary.csv",
             E + "cma-es/results/fig7/summary.csv"]:
    for row in csv.DictReader(open(path)):
        FIG7[row["name"]] = row

FIG3_NAMES = {  # explorer -> fig3 name pattern, {u} the updater
    "diagonal-constant": ["power:correlated-constant"],
}


def fig3_name(u, e):
    old = {"uncorrelated-constant": "uncorrelated-constant", "uncorrelated-updating": "uncorrelated-updating",
           "correlated-constant": "correlated-constant", "eigen-lambda": "correlated-updating",
           "pi-bb-covariance": "pi-bb-covariance", "cma-es": "cma-es", "smooth-cma-es": "smooth-cma-es"}[e]
    for name in [f"{old}" if u == "power" else None, f"{u}-{old}", f"fig3-{u}-{old}"]:
        if name and name in FIG3 and not (u == "power" and name == old and old in ("pi-bb-covariance",)):
            return FIG3[name]
    return None


def fig7_name(u, e, start):
    old = {"eigen-lambda": "eigen-lambda", "correlated-constant": "beta-schedule"}.get(e, e)
    for name in [f"{old}-{start}" if u == "power" else None, f"{u}-{old}-{start}",
                 f"fig7-{start}-{u}-{old}"]:
        if name and name in FIG7:
            return FIG7[name]
    return None


def f3(row):
    if row is None:
        return "-", "-"
    to = f"{row['rollouts_to_0.9'] or 'never'} / {row['rollouts_to_0.95'] or 'never'}"
    return f"{float(row['final_mean']):.4f} +- {float(row['final_std']):.4f}", to


def f7(row):
    if row is None:
        return "-"
    rate = float(row["success_rate"])
    if not row["rollouts_to_success_median"]:
        return f"{rate:.0%}"
    med = float(row["rollouts_to_success_median"])
    q1, q3 = float(row["rollouts_to_success_q1"]), float(row["rollouts_to_success_q3"])
    return f"{rate:.0%}, {med:g} ({q1:g}-{q3:g})"


EXPLORERS = [("uncorrelated-constant", "diagonal-constant"), ("uncorrelated-updating", "diagonal-adaptive"),
             ("correlated-constant", "correlated (Fig. 3: constant beta; ball-in-cup: tanh schedule)"),
             ("eigen-lambda", "eigen-lambda"), ("pi-bb-covariance", "pi-bb-covariance"),
             ("cma-es", "cma-es (C_0 = I)"), ("smooth-cma-es", "cma-es, smooth (C_0 = R^-1 normalised)")]
print("| updater | explorer | Fig. 3 final return | Fig. 3 to 0.9 / 0.95 | +80 mm: success, 5th catch | -80 mm: success, 5th catch | limits hit |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for u in ["power", "pi2", "pi-bb", "cma-es"]:
    for e, label in EXPLORERS:
        a = fig3_name(u, e)
        far, short = fig7_name(u, e, "far"), fig7_name(u, e, "short")
        if a is None and far is None and short is None:
            continue
        fin, to = f3(a)
        limits = {r["limits_hit_rate"] for r in (far, short) if r is not None}
        lim = "-" if not limits else " / ".join(f"{float(x):.2f}" for x in sorted(limits))
        print(f"| {u} | {label} | {fin} | {to} | {f7(far)} | {f7(short)} | {lim} |")
