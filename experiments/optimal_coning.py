"""Derive coning-optimal and polynomial-optimal coefficients with dqnav.tune; plot drift vs Ωh.

Usage: python experiments/optimal_coning.py [--quick]

Writes experiments/results/optimal_coning.{csv,md,png}. Every number is computed by the library
(optax fit + rational recovery confirmed by re-evaluation), none is typed in.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import _results  # noqa: E402  (experiments/ is on sys.path for scripts and notebooks)

from dqnav import tune  # noqa: E402

RESULTS = _results.RESULTS


def families(quick: bool = False):
    """The structures of issue 5: cross-with-last n = 2…6, Miller, symmetric four, history."""
    ns = range(2, 5) if quick else range(2, 7)
    out = [tune.cross_with_last(n) for n in ns]
    out += [tune.miller(), tune.symmetric_four()]
    out += [tune.cross_with_last(n, h) for h in (1, 2) for n in ((1, 2) if quick else (1, 2, 3))]
    return out


def _fmt(res):
    if res.exact is not None:
        return ", ".join(str(f) for f in res.exact)
    return ", ".join(f"{c:.6g}" for c in res.coefficients)


def table(quick: bool = False, x_max: float = 1.0):
    """Rows: structure, objective, coefficients, degree, order, leading term, coning drift."""
    rows = []
    for s in families(quick):
        for obj in ("coning", "polynomial", "coning-band"):
            kw = {"x_max": x_max} if obj == "coning-band" else {}
            res = tune.fit(s, obj, **kw)
            # residual drift of this algorithm under classical coning, leading term in Ωh
            sysm_lead = tune.coning_leading(res)
            rows.append(
                dict(
                    structure=s.label,
                    terms=" ; ".join(s.names),
                    objective=obj if obj != "coning-band" else f"coning-band(x_max={x_max})",
                    coefficients=_fmt(res),
                    exact=res.exact is not None,
                    degree="" if res.degree is None else res.degree,
                    leading=str(res.leading),
                    coning_drift=str(sysm_lead),
                    unique=res.unique,
                    result=res,
                )
            )
    return rows


def write_table(rows, stem="optimal_coning"):
    _results.write_table(rows, stem)


def drift_curves(results, lam, alpha=1e-3):
    """Measured α² drift per step (Richardson in α on the full coning motion) and prediction."""
    out = []
    for res in results:
        e1 = np.asarray(tune.coning_drift(res.algorithm, lam, alpha))
        e2 = np.asarray(tune.coning_drift(res.algorithm, lam, 2 * alpha))
        out.append(((4 * e1 - e2) / 3, tune.series_value(res, lam, "coning")))
    return out


def figure(results, path=None, lam=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lam = np.geomspace(0.08, 1.0, 12) if lam is None else lam
    curves = drift_curves(results, lam)
    fig, ax = plt.subplots(figsize=(7, 5))
    for res, (meas, pred) in zip(results, curves, strict=True):
        slope = np.polyfit(np.log(lam[:6]), np.log(np.abs(meas[:6])), 1)[0]
        (line,) = ax.loglog(lam, np.abs(meas), "o", ms=4)
        ax.loglog(
            lam,
            np.abs(pred),
            "-",
            color=line.get_color(),
            label=f"{res.structure.label} [{res.objective.name}]  slope {slope:.2f}",
        )
    ax.set_xlabel("Ωh (sub-interval)")
    ax.set_ylabel("|drift per step| / α²  (cone axis)")
    ax.set_title("Classical coning: measured (dots) vs predicted α² drift (lines)")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    rows = table(args.quick)
    write_table(rows)
    pick = [r["result"] for r in rows if r["objective"] == "coning"][:3]
    pick += [
        r["result"]
        for r in rows
        if r["structure"] == "Miller three-sample" and r["objective"] == "polynomial"
    ]
    figure(pick, RESULTS / "optimal_coning.png")
    for r in rows:
        print(f"{r['structure']:38s} {r['objective']:24s} {r['coefficients']:60s} {r['leading']}")


if __name__ == "__main__":
    main()
