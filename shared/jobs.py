"""``doorpass jobs``: run a doorpass command on a Ray cluster's job server and follow it.

``doorpass jobs submit collect --store /data/demos.zarr --episodes 1000 --workers 64`` runs
``doorpass collect ...`` as a Ray Job: its driver runs on the head node (paths are the head's), and
joins that cluster through the ``RAY_ADDRESS`` Ray sets for it. The job itself reserves no CPU
(``entrypoint_num_cpus=0``), leaving every core to the rollouts it starts. doorpass must be installed
on the cluster's nodes (``deploy/ray/``).
"""

from __future__ import annotations

import argparse
import os
import shlex
from collections.abc import Callable
from typing import Any

from doorpass.commandline import add_common
from doorpass.errors import DoorpassError

JOB_SERVER_PORT = 8265
"""Port of a Ray head's dashboard, where its job server listens."""
DEFAULT_JOB_SERVER = f"http://127.0.0.1:{JOB_SERVER_PORT}"


class JobError(DoorpassError):
    """The job server refused a request or does not know the job."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("jobs", help="submit jobs to a Ray cluster's job server and follow them")
    jobs = parser.add_subparsers(dest="jobs_command", metavar="ACTION", parser_class=type(parser))
    submit_parser = jobs.add_parser("submit", help="submit 'doorpass ARGS...' as a Ray job; prints its id")
    _add_address(submit_parser)
    add_common(submit_parser)
    submit_parser.add_argument(
        "job_args", nargs=argparse.REMAINDER, help="the doorpass command to run, e.g. collect --store ..."
    )
    submit_parser.set_defaults(handler=submit)
    for action, handler in (("status", status), ("logs", logs)):
        sub = jobs.add_parser(action, help=f"{action} of a submitted job")
        sub.add_argument("job_id")
        _add_address(sub)
        add_common(sub)
        sub.set_defaults(handler=handler)


def _add_address(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--address",
        default=None,
        help="job server, e.g. http://HEAD:8265 "
        f"(default: $RAY_API_SERVER_ADDRESS, an http:// $RAY_ADDRESS, else {DEFAULT_JOB_SERVER})",
    )


def submit(args: argparse.Namespace) -> dict[str, Any]:
    """Submit ``doorpass JOB_ARGS`` (checked here first) as a Ray job; returns its id."""
    from doorpass.cli import build_parser

    job_args = list(args.job_args)
    if not job_args:
        raise JobError("jobs submit: give the doorpass command to run, e.g. 'jobs submit collect --store ...'")
    if job_args[0] == "jobs":
        raise JobError("jobs submit: a job cannot submit jobs")
    build_parser().parse_args(job_args)  # a malformed command fails here, not on the cluster
    entrypoint = shlex.join(["doorpass", *job_args])
    address = job_server(args.address)
    metadata = {"doorpass_command": job_args[0]}
    job_id = _call(
        address,
        lambda client: client.submit_job(entrypoint=entrypoint, entrypoint_num_cpus=0, metadata=metadata),
    )
    return {"job_id": job_id, "address": address, "entrypoint": entrypoint}


def status(args: argparse.Namespace) -> dict[str, Any]:
    """Status of a job: ``PENDING``, ``RUNNING``, ``SUCCEEDED``, ``FAILED`` or ``STOPPED``."""
    address = job_server(args.address)
    details = _call(address, lambda client: client.get_job_info(args.job_id))
    return {
        "job_id": args.job_id,
        "status": details.status.value,
        "message": details.message,
        "entrypoint": details.entrypoint,
        "start_time": details.start_time,
        "end_time": details.end_time,
        "address": address,
    }


def logs(args: argparse.Namespace) -> dict[str, Any]:
    """Print a job's output so far; returns its id and status."""
    address = job_server(args.address)
    text = _call(address, lambda client: client.get_job_logs(args.job_id))
    print(text, end="" if text.endswith("\n") or not text else "\n")
    state = _call(address, lambda client: client.get_job_status(args.job_id))
    return {"job_id": args.job_id, "status": state.value, "address": address}


def job_server(flag: str | None) -> str:
    """The job server's URL: the flag, ``$RAY_API_SERVER_ADDRESS``, an http ``$RAY_ADDRESS``, or local."""
    ray_address = os.environ.get("RAY_ADDRESS", "")
    address = (
        flag
        or os.environ.get("RAY_API_SERVER_ADDRESS")
        or (ray_address if ray_address.startswith(("http://", "https://")) else None)
        or DEFAULT_JOB_SERVER
    )
    return address if "://" in address else f"http://{address}"


def _call(address: str, request: Callable[[Any], Any]) -> Any:
    """Run ``request(client)`` against the job server at ``address``; failures become one line."""
    from doorpass.cluster import check_reachable

    check_reachable(address, default_port=JOB_SERVER_PORT, what="the Ray job server")
    from ray.job_submission import JobSubmissionClient

    try:
        return request(JobSubmissionClient(address))
    except (RuntimeError, ValueError, ConnectionError) as error:
        lines = [line.strip() for line in str(error).strip().splitlines() if line.strip()]
        raise JobError(f"job server {address}: {lines[-1] if lines else type(error).__name__}") from None
