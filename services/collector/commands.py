"""Sub-commands of the data service: ``collect``, ``dataset`` (``expert`` is :mod:`doorpass.expert.commands`)."""

from __future__ import annotations

import argparse

from doorpass.commandline import add_common, add_overrides, add_ray, lazy_handler, non_negative_int, positive_int
from doorpass.expert.commands import add_action_noise


def register(subparsers: argparse._SubParsersAction) -> None:
    collect = subparsers.add_parser("collect", help="expert rollouts on Ray into a zarr store")
    collect.add_argument("--store", required=True, help="the zarr store: a directory or s3://BUCKET/PREFIX (created if missing)")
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
    info.add_argument("--store", required=True, help="the zarr store: a directory or s3://BUCKET/PREFIX")
    add_common(info)
    info.set_defaults(handler=lazy_handler("doorpass.services.collector.dataset:info"))
    export = actions.add_parser("export", help="export to the diffusion_policy replay-buffer layout")
    export.add_argument("--store", required=True, help="the zarr store: a directory or s3://BUCKET/PREFIX")
    export.add_argument("--out", required=True, help="path of the zarr replay buffer to write")
    add_common(export)
    export.set_defaults(handler=lazy_handler("doorpass.services.collector.dataset:export"))

