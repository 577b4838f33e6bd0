"""Sub-commands of the data service: ``expert``, ``collect``, ``dataset``."""

from __future__ import annotations

import argparse

from doorpass.commandline import (
    add_common,
    add_overrides,
    add_ray,
    lazy_handler,
    non_negative_float,
    non_negative_int,
    positive_int,
)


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
    expert.set_defaults(handler=lazy_handler("doorpass.services.collector.expert_run:run"))

    collect = subparsers.add_parser("collect", help="expert rollouts on Ray into a zarr store")
    collect.add_argument("--store", required=True, help="path of the zarr store (created if missing)")
    collect.add_argument("--episodes", type=positive_int, required=True, help="episodes to collect")
    collect.add_argument("--workers", type=positive_int, default=1, help="parallel rollout workers (default: 1)")
    collect.add_argument("--seed", type=non_negative_int, default=0, help="collection seed (default: 0)")
    collect.add_argument("--preset", default="paper", help="sim preset under configs/sim (default: paper)")
    collect.add_argument("--scenario", default="nominal", help="nominal | disturbance (default: nominal)")
    add_action_noise(collect)
    add_overrides(collect)
    add_ray(collect)
    add_common(collect)
    collect.set_defaults(handler=lazy_handler("doorpass.services.collector.collect:run"))

    dataset = subparsers.add_parser("dataset", help="inspect or export a store")
    actions = dataset.add_subparsers(dest="dataset_command", metavar="ACTION", parser_class=type(dataset))
    info = actions.add_parser("info", help="episodes, steps, success, bytes, schema version")
    info.add_argument("--store", required=True, help="path of the zarr store")
    add_common(info)
    info.set_defaults(handler=lazy_handler("doorpass.services.collector.dataset:info"))
    export = actions.add_parser("export", help="export to the diffusion_policy replay-buffer layout")
    export.add_argument("--store", required=True, help="path of the zarr store")
    export.add_argument("--out", required=True, help="path of the zarr replay buffer to write")
    add_common(export)
    export.set_defaults(handler=lazy_handler("doorpass.services.collector.dataset:export"))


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
