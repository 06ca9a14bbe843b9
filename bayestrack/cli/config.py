"""``bayestrack config --method M``: every setting of a method and its default, as YAML."""
from __future__ import annotations

from bayestrack.cli.options import add_settings_args, resolve_settings
from bayestrack.methods import get_method


def add_parser(sub):
    p = sub.add_parser("config", help="print a method's settings (model and engine) as YAML",
                       description="Print every setting of a method (model spec and engine "
                                   "configuration) with its default, as YAML that --config "
                                   "reads back; --config and --set show their effect.")
    p.add_argument("--method", "-m", required=True,
                   help="inference method: map, batch, rjmcmc, ensemble, pf, pointcloud")
    add_settings_args(p)
    return p


def run(args) -> int:
    method = get_method(args.method)
    settings = resolve_settings(args, method)
    header = f"bayestrack config --method {method.name}: {method.description}"
    if method.model_defaults:
        changed = ", ".join(f"model.{k}={v}" for k, v in method.model_defaults.items())
        header += f"\nthis method's model defaults differ from the common ones: {changed}"
    if method.moving_model_defaults:
        changed = ", ".join(f"model.{k}={v}" for k, v in method.moving_model_defaults.items())
        header += f"\non a moving rig (a recording with odometry) also: {changed}"
    from bayestrack.settings import settings_yaml

    print(settings_yaml(settings, header), end="")
    return 0
