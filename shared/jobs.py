"""``doorpass jobs``: submit doorpass jobs to a Ray cluster's job server and follow them."""

from __future__ import annotations

import argparse

from doorpass.commandline import add_common, not_built


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("jobs", help="submit jobs to a Ray cluster's job server and follow them")
    jobs = parser.add_subparsers(dest="jobs_command", metavar="ACTION", parser_class=type(parser))
    submit = jobs.add_parser("submit", help="submit 'doorpass ARGS...' as a Ray job; prints its id")
    submit.add_argument("--address", default=None, help="job server, e.g. http://HEAD:8265 (default: $RAY_ADDRESS)")
    submit.add_argument("job_args", nargs=argparse.REMAINDER, help="the doorpass command to run, e.g. collect --store ...")
    add_common(submit)
    submit.set_defaults(handler=not_built("jobs submit"))
    for action in ("status", "logs"):
        sub = jobs.add_parser(action, help=f"{action} of a submitted job")
        sub.add_argument("job_id")
        sub.add_argument("--address", default=None, help="job server (default: $RAY_ADDRESS)")
        add_common(sub)
        sub.set_defaults(handler=not_built(f"jobs {action}"))
