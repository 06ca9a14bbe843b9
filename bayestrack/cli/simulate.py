"""``bayestrack simulate OUT``: write a simulated recording (FORMAT.md)."""
from __future__ import annotations

import argparse
import math
import re

from bayestrack.errors import UsageError

_HELP = """\
Simulate people walking in a furnished 6 x 4 m room watched by overlapping depth
cameras about 3 m up, and write the recording to OUT: rig.yaml, camN/depth/*.png
(16-bit, millimetres, with stereo noise sd = 0.002 + 0.0025 z^2, dropouts and flying
pixels at depth edges), camN/rgb/*.png, camN/background.png (the empty room) and
gt.csv (with each person's height, the top of the head).

People are articulated bodies (ellipsoid head and torso, capsule legs and arms
swinging as they walk), adults and children (heights from a mixture, or uniform with
--heights LO,HI), among a table, chairs, a cabinet and a bin: not the cylinders the
inference assumes. --ideal draws the model's own cylinder people instead (teaching).

People: with --people N exactly N people are in the area for the whole recording.
With --enter-leave, N is instead the most present at once: people come in and go out
through the border of the area, so the count varies between 0 and N over time (gt.csv
only has rows for people inside the area). The same --seed gives identical files."""


def _size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 376x240, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def _heights(text: str) -> tuple[float, float]:
    m = re.fullmatch(r"\s*([0-9.]+)\s*,\s*([0-9.]+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected LO,HI in metres such as 1.5,1.9, "
                                         f"got {text!r}")
    return float(m.group(1)), float(m.group(2))


def add_parser(sub):
    p = sub.add_parser("simulate", help="write a simulated recording",
                       description=_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", metavar="OUT", help="folder to write (must be empty or absent, "
                                              "unless --overwrite)")
    p.add_argument("--people", type=int, default=3, metavar="N",
                   help="people in the area the whole time (with --enter-leave: the most "
                        "at once) (default: 3)")
    p.add_argument("--enter-leave", action="store_true",
                   help="people enter and leave through the area border; the count varies "
                        "between 0 and --people")
    p.add_argument("--frames", type=int, default=100, metavar="T",
                   help="number of frames (default: 100)")
    p.add_argument("--cameras", type=int, default=None, metavar="C",
                   help="number of depth cameras (default: 3; with --robot 1, or 2 for "
                        "one ahead and one behind)")
    p.add_argument("--robot", choices=("corridor", "loop"), default=None,
                   help="a moving robot instead of the room: RGB-D cameras ~1.2 m up on "
                        "a base driving down a corridor or round a loop; writes "
                        "odometry.csv (true) and odometry_noisy.csv (wheel odometry)")
    p.add_argument("--seed", type=int, default=0, metavar="S",
                   help="random seed; the same seed gives identical files (default: 0)")
    p.add_argument("--size", type=_size, default=(376, 240), metavar="WxH",
                   help="image size in pixels (default: 376x240)")
    p.add_argument("--fps", type=float, default=10.0, help="frame rate (default: 10)")
    p.add_argument("--no-rgb", action="store_true", help="do not write colour images")
    p.add_argument("--no-noise", action="store_true",
                   help="exact depth (millimetre rounding only): no noise, no dropouts")
    p.add_argument("--ideal", action="store_true",
                   help="people from the model's own family (cylinder and sphere), the "
                        "plain room and the old noise sd = 0.002 z^2, for teaching")
    p.add_argument("--mismatch", action="store_true",
                   help="cylinder people with body shapes far from the default model "
                        "(radius 0.15-0.28 m, body height 1.2-1.75 m)")
    p.add_argument("--heights", type=_heights, default=None, metavar="LO,HI",
                   help="draw statures uniformly from LO to HI metres (default: adults "
                        "N(1.70, 0.09) and 15%% children 1.0-1.5 m)")
    p.add_argument("--crowd", action="store_true",
                   help="people walk close together (0.45-0.6 m between neighbours)")
    p.add_argument("--first-frame", type=int, default=0, metavar="F",
                   help="number of the first frame (default: 0)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an earlier recording in OUT")
    return p


def run(args) -> int:
    from bayestrack.cli.common import progress
    from bayestrack.sim import DepthNoise, SimulationConfig, simulate

    if args.robot is not None:
        return _run_robot(args)
    args.cameras = 3 if args.cameras is None else args.cameras
    for name in ("frames", "cameras"):
        if getattr(args, name) < 1:
            raise UsageError(f"must be at least 1, got {getattr(args, name)}", field=f"--{name}")
    if args.people < 0:
        raise UsageError(f"must not be negative, got {args.people}", field="--people")
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise UsageError(f"must be a positive number, got {args.fps:g}", field="--fps")
    if args.seed < 0:
        raise UsageError(f"must not be negative, got {args.seed}", field="--seed")
    if args.first_frame < 0:
        raise UsageError(f"must not be negative, got {args.first_frame}", field="--first-frame")
    config = SimulationConfig(people=args.people, frames=args.frames, cameras=args.cameras,
                              size=tuple(args.size), fps=args.fps,
                              enter_leave=args.enter_leave, mismatch=args.mismatch,
                              ideal=args.ideal, heights=args.heights,
                              crowd=args.crowd, rgb=not args.no_rgb,
                              first_frame=args.first_frame,
                              noise=DepthNoise.off() if args.no_noise else None)
    out = simulate(args.out, config, rng=args.seed, overwrite=args.overwrite,
                   progress=lambda it, n: progress(it, total=n, desc="simulate"))
    print(f"wrote {out} ({config.frames} frames, {config.cameras} cameras, "
          f"{'up to ' if config.enter_leave else ''}{config.people} people)")
    return 0


def _run_robot(args) -> int:
    from bayestrack.cli.common import progress
    from bayestrack.sim import DepthNoise
    from bayestrack.sim.robot import RobotConfig, simulate_robot

    # the robot's walkers are drawn from the realistic (or --ideal) bodies alone
    refused = [flag for flag, given in (("--enter-leave", args.enter_leave),
                                        ("--mismatch", args.mismatch),
                                        ("--heights", args.heights is not None),
                                        ("--crowd", args.crowd)) if given]
    if refused:
        raise UsageError("not available with --robot", field="/".join(refused))
    config = RobotConfig(path=args.robot, people=args.people, frames=args.frames,
                         fps=args.fps, cameras=1 if args.cameras is None else args.cameras,
                         size=tuple(args.size), rgb=not args.no_rgb,
                         first_frame=args.first_frame,
                         noise=DepthNoise.off() if args.no_noise else None,
                         ideal=args.ideal)
    out = simulate_robot(args.out, config, rng=args.seed, overwrite=args.overwrite,
                         progress=lambda it, n: progress(it, total=n, desc="simulate"))
    print(f"wrote {out} (robot on a {args.robot} path, {config.frames} frames at "
          f"{config.fps:g} fps, {config.cameras} camera(s), {config.people} people)")
    return 0
