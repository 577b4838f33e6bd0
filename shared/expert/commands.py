"""Sub-command of the expert: ``doorpass expert`` (the handler is :func:`doorpass.expert.report.run`).

Also the ``--action-noise`` option, which ``doorpass collect`` shares: the noise is the expert's
(:mod:`doorpass.expert.action_noise`).
"""

from __future__ import annotations

import argparse

from doorpass.commandline import add_common, add_overrides, lazy_handler, non_negative_float, non_negative_int, positive_int


def register(subparsers: argparse._SubParsersAction) -> None:
    expert = subparsers.add_parser(
        "expert", help="run the expert alone and report success and per-stage results"
    )
    expert.add_argument("--episodes", type=positive_int, default=10, help="episodes to run (default: 10)")
    expert.add_argument(
        "--seed", type=non_negative_int, default=0, help="collection seed, as for collect (default: 0)"
    )
    expert.add_argument("--preset", default="paper", help="sim preset under configs/sim (default: paper)")
    expert.add_argument(
        "--scenario", default="nominal", help="nominal | disturbance (default: nominal; unseen_colors is held out for evaluation)"
    )
    expert.add_argument("--video", default=None, metavar="PATH", help="write a video of the first episode")
    add_action_noise(expert)
    add_overrides(expert)
    add_common(expert)
    expert.set_defaults(handler=lazy_handler("doorpass.expert.report:run"))


def add_action_noise(parser: argparse.ArgumentParser) -> None:
    """``--action-noise SCALE``: DART noise on the executed actions (:mod:`doorpass.expert.action_noise`)."""
    parser.add_argument(
        "--action-noise",
        type=non_negative_float,
        default=0.0,
        metavar="SCALE",
        help="perturb the executed actions by this multiple of the default noise while recording the "
        "expert's own (DART); each episode draws its share from [0, SCALE] (default: 0, none)",
    )
