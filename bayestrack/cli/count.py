"""``bayestrack count REC [--method M] --out counts.csv``."""
from __future__ import annotations

from bayestrack.cli.options import resolve_settings
from bayestrack.cli.runner import add_method_args, run_rows
from bayestrack.methods import get_method


def add_parser(sub):
    p = sub.add_parser("count", help="count people in every frame, with a posterior",
                       description="Write frame,n[,p0,p1,...]: n the most probable count "
                                   "and pk the posterior probability of k people in view. "
                                   "Methods without a count posterior report the number of "
                                   "their people in view, by the same rule.")
    add_method_args(p, default_method="rjmcmc", people=False)
    return p


def _row(r: dict) -> dict:
    out = {"n": int(r["n"])}
    if r.get("p") is not None:
        out.update({f"p{k}": float(v) for k, v in enumerate(r["p"])})
    return out


def run(args) -> int:
    method = get_method(args.method)
    settings = resolve_settings(args, method)
    return run_rows(args, "count", [],
                    lambda rec, frames, rng: method.count(rec, frames, rng=rng,
                                                          settings=settings),
                    row_filter=_row, dynamic_columns=lambda r: ["frame", *r.keys()],
                    method=method, settings=settings)
