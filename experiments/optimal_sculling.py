"""Sculling coefficients by transference (2.3), their equality with the coning ones (duality),
and the velocity error on classical sculling falling at the predicted rate.

Usage: python experiments/optimal_sculling.py [--quick]

Writes experiments/results/optimal_sculling.{csv,md,png}.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import _results  # noqa: E402  (experiments/ is on sys.path for scripts and notebooks)

from dqnav import tune  # noqa: E402

RESULTS = _results.RESULTS


def structures(quick: bool = False):
    if quick:
        return [
            tune.cross_with_last(2),
            tune.cross_with_last(3),
            tune.miller(),
            tune.symmetric_four(),
            tune.cross_with_last(1, 1),
            tune.cross_with_last(2, 1),
        ]
    out = [tune.cross_with_last(n) for n in (2, 3, 4, 5, 6)]
    out += [tune.miller(), tune.symmetric_four()]
    return out + [tune.cross_with_last(n, h) for h in (1, 2) for n in (1, 2)]


def table(quick: bool = False):
    """Sculling optimum (dual part, transferred algorithm) vs coning optimum, per structure."""
    rows = []
    for s in structures(quick):
        sc = tune.fit(s, "sculling")
        co = tune.fit(s, "coning")
        rows.append(
            dict(
                structure=s.label,
                sculling=", ".join(map(str, sc.exact)) if sc.exact else str(sc.coefficients),
                coning=", ".join(map(str, co.exact)) if co.exact else str(co.coefficients),
                same=sc.exact == co.exact,
                leading=str(sc.leading),
                predicted_global_rate=sc.order - 1,
                result=sc,
            )
        )
    return rows


def write_table(rows, stem="optimal_sculling"):
    _results.write_table(rows, stem)


def velocity_errors(result, lams, angle=1e-3, periods=1.0):
    """|W_I error| after ``periods`` of classical sculling (Ω = 2π), per λ = Ωh."""
    k = result.structure.k
    hs = [lam / (2 * np.pi) for lam in lams]
    # keep an integer number of steps per period: round h to a divisor
    out = []
    for h in hs:
        steps = max(1, int(round(periods / (k * h))))
        h_eff = periods / (k * steps)
        out.append(
            (
                2 * np.pi * h_eff,
                tune.sculling_velocity_error(result.algorithm, h_eff, periods=periods, angle=angle),
            )
        )
    return np.array(out)


def figure(results, path=None, lams=None, angle=1e-3):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lams = np.array([0.2, 0.3, 0.45, 0.6]) if lams is None else lams
    fig, ax = plt.subplots(figsize=(7, 5))
    slopes = {}
    for res in results:
        data = velocity_errors(res, lams, angle)
        slope = np.polyfit(np.log(data[:, 0]), np.log(data[:, 1]), 1)[0]
        slopes[res.structure.label] = slope
        ax.loglog(
            data[:, 0],
            data[:, 1],
            "o-",
            label=f"{res.structure.label}: slope {slope:.2f} (predicted {res.order - 1})",
        )
    ax.set_xlabel("Ωh (sub-interval)")
    ax.set_ylabel("|velocity error| after one period")
    ax.set_title(f"Classical sculling (A_θ = {angle}), transferred coning-optimal algorithms")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig, slopes


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    rows = table(args.quick)
    write_table(rows)
    pick = [r["result"] for r in rows[:2]]
    _, slopes = figure(pick, RESULTS / "optimal_sculling.png")
    for r in rows:
        print(f"{r['structure']:36s} same={r['same']}  {r['sculling']:50s} {r['leading']}")
    print("measured slopes:", slopes)


if __name__ == "__main__":
    main()
