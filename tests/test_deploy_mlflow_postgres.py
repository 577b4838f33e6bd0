"""The team's tracking server as ``deploy/mlflow`` sets it up, against real servers on this machine.

A PostgreSQL server (Debian's package) runs from a temp folder; ``deploy/mlflow/create-database.sh``
makes its role and database; ``deploy/mlflow/run-mlflow-server.sh`` starts ``mlflow server`` on it
(served artifacts) from the shipped ``mlflow.env`` with this machine's values. A tiny training run,
an evaluation and a promotion then go through the server over HTTP, and the registry's alias is
read back through the REST API. Bad input: a tracking server that does not answer, databases at
another schema version (the client's and the server's), a server's database refusing its password,
each refused in one line, nothing written.

PostgreSQL refuses to run as root: as root its programs run as the ``postgres`` user (``nobody``
where there is none). ``make test`` installs Debian's ``postgresql`` when it is missing; without
it the server tests say they are skipped.
"""

from __future__ import annotations

import hashlib
import json
import os
import pwd
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from doorpass.cli import main
from mlflow_support import wait_healthy
from train_support import STATE_TINY, run_here, sets, write_store

DEPLOY = Path(__file__).resolve().parents[1] / "deploy" / "mlflow"
VENV_BIN = str(Path(sys.executable).parent)
SHORT = ["--set", "episode.time_limit=2.0"]
"""Evaluation episodes of 20 control steps: the loop runs, nothing passes the door."""
OLD_SCHEMA = "451aebb31d03"
"""A revision of MLflow's own migrations, older than this MLflow's."""


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def postgres_bin() -> Path | None:
    """The folder of PostgreSQL's server programs: where ``initdb`` on PATH lives, else the newest
    ``/usr/lib/postgresql/N/bin`` (Debian keeps them off PATH)."""
    found = shutil.which("initdb")
    folders = [Path(found).resolve().parent] if found else []
    versions = Path("/usr/lib/postgresql").glob("*/bin")
    folders += sorted(versions, key=lambda p: [int(n) for n in p.parent.name.split(".") if n.isdigit()], reverse=True)
    for folder in folders:
        if all((folder / name).is_file() for name in ("initdb", "pg_ctl", "postgres", "psql")):
            return folder
    return None


def as_server_user(user: str | None, *command: str) -> list[str]:
    return ["runuser", "-u", user, "--", *command] if user else list(command)


class PostgresServer:
    """A PostgreSQL server in its own temp folder on a free loopback port: local socket connections
    are trusted (the superuser ``postgres``), TCP connections need a password (scram-sha-256)."""

    def __init__(self, bin_dir: Path) -> None:
        self.bin = bin_dir
        self.user = None
        if os.geteuid() == 0:
            self.user = "postgres" if _has_user("postgres") else "nobody"
        self.folder = Path(tempfile.mkdtemp(prefix="dppg", dir="/tmp"))  # short: it holds the socket
        if self.user:
            shutil.chown(self.folder, self.user)
        self.port = free_port()
        data = self.folder / "data"
        self._run("initdb", "-D", str(data), "-U", "postgres", "--auth-local=trust", "--auth-host=scram-sha-256",
                  "-E", "UTF8", "--locale=C", "--no-sync")  # fmt: skip
        options = f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.folder} -c fsync=off"
        self._run("pg_ctl", "-D", str(data), "-l", str(self.folder / "server.log"), "-o", options, "-w", "start")

    def _run(self, program: str, *args: str) -> None:
        command = as_server_user(self.user, str(self.bin / program), *args)
        done = subprocess.run(command, cwd=self.folder, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, f"{program}: {done.stderr[-2000:]}"

    def admin_env(self) -> dict[str, str]:
        """Environment in which psql (and create-database.sh) reach the server as its superuser."""
        path = f"{self.bin}:{VENV_BIN}:{os.environ.get('PATH', '')}"
        return {**os.environ, "PATH": path, "PGHOST": str(self.folder), "PGPORT": str(self.port), "PGUSER": "postgres"}

    def stop(self) -> None:
        subprocess.run(as_server_user(self.user, str(self.bin / "pg_ctl"), "-D", str(self.folder / "data"),
                                      "-m", "immediate", "stop"), capture_output=True, timeout=60)  # fmt: skip
        shutil.rmtree(self.folder, ignore_errors=True)


def _has_user(name: str) -> bool:
    try:
        pwd.getpwnam(name)
        return True
    except KeyError:
        return False


def create_database(server: PostgresServer, *args: str, password: str | None = None) -> subprocess.CompletedProcess:
    env = server.admin_env()
    env.pop("MLFLOW_DB_PASSWORD", None)
    if password is not None:
        env["MLFLOW_DB_PASSWORD"] = password
    return subprocess.run([str(DEPLOY / "create-database.sh"), *args], env=env, capture_output=True, text=True,
                          timeout=60)  # fmt: skip


def env_file(folder: Path, backend_uri: str, port: int) -> Path:
    """The shipped ``mlflow.env`` with this machine's database, folder, host and port in it."""
    machine = {
        "MLFLOW_BACKEND_STORE_URI": backend_uri,
        "MLFLOW_ARTIFACTS_DESTINATION": (folder / "artifacts").as_uri(),
        "MLFLOW_HOST": "127.0.0.1",
        "MLFLOW_PORT": str(port),
        "MLFLOW_WORKERS": "1",
        "MLFLOW_ALLOWED_HOSTS": f"127.0.0.1:{port},localhost:{port}",
    }
    lines, replaced = [], set()
    for line in (DEPLOY / "mlflow.env").read_text().splitlines():
        key = line.split("=", 1)[0]
        if key in machine:
            line = f"{key}={machine[key]}"
            replaced.add(key)
        lines.append(line)
    assert replaced == set(machine)
    target = folder / "mlflow.env"
    target.write_text("\n".join(lines) + "\n")
    return target


def start_mlflow(env_path: Path, log_path: Path) -> subprocess.Popen:
    env = {**os.environ, "PATH": f"{VENV_BIN}:{os.environ.get('PATH', '')}"}
    with open(log_path, "w") as log:
        return subprocess.Popen([str(DEPLOY / "run-mlflow-server.sh"), str(env_path)], env=env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip


def stop_process_group(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def sql(backend_uri: str, statement: str, *params) -> list[tuple] | None:
    """Run one statement on the database of an MLflow backend URI, committed; its rows if any."""
    import psycopg2

    connection = psycopg2.connect(libpq_uri(backend_uri))
    try:
        with connection, connection.cursor() as cursor:
            cursor.execute(statement, params)
            return cursor.fetchall() if cursor.description else None
    finally:
        connection.close()


def libpq_uri(backend_uri: str) -> str:
    """An MLflow (SQLAlchemy) PostgreSQL URI as libpq's programs take it."""
    return backend_uri.replace("postgresql+psycopg2://", "postgresql://")


def rest(url: str, endpoint: str, **query) -> dict:
    with urllib.request.urlopen(f"{url}{endpoint}?{urllib.parse.urlencode(query)}", timeout=10) as response:
        return json.loads(response.read())


@pytest.fixture(scope="module")
def postgres():
    bin_dir = postgres_bin()
    if bin_dir is None:
        pytest.skip("PostgreSQL is not installed (apt-get install -y postgresql): the team-server checks are skipped")
    server = PostgresServer(bin_dir)
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def team_server(postgres, tmp_path_factory):
    """``mlflow server`` on the PostgreSQL database create-database.sh made; yields (url, folder, uri)."""
    folder = tmp_path_factory.mktemp("team")
    made = create_database(postgres)
    assert made.returncode == 0, made.stderr
    backend_uri = made.stdout.strip().removeprefix("MLFLOW_BACKEND_STORE_URI=")
    port = free_port()
    server = start_mlflow(env_file(folder, backend_uri, port), folder / "server.log")
    try:
        url = f"http://127.0.0.1:{port}"
        wait_healthy(url, server, folder / "server.log")
        yield url, folder, backend_uri
    finally:
        stop_process_group(server)


@pytest.mark.slow
def test_a_run_its_evaluation_and_its_promotion_live_on_the_team_server(ray_session, postgres, team_server, capsys):
    url, folder, backend_uri = team_server
    store = write_store(folder / "store.zarr", episodes=2)
    train = ["train", "--store", str(store), "--config", "state", "--steps", "2", "--checkpoint-every", "2",
             "--batch-size", "8", *sets(STATE_TINY)]  # fmt: skip
    run_id = run_here(train, url, folder)["run_id"]

    code = main(["eval", "--run", run_id, "--episodes", "1", "--seed", "82", *SHORT, "--tracking-uri", url, "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    history = rest(url, "/api/2.0/mlflow/metrics/get-history", run_id=run_id, metric_key="eval/nominal/seed_82/episodes")
    assert [(m["step"], m["value"]) for m in history["metrics"]] == [(2, 1.0)]

    code = main(["promote", "--run", run_id, "--name", "door", "--min-success", "0", "--episodes", "1",
                 "--seed", "81", *SHORT, "--tracking-uri", url, "--json"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    assert json.loads(out.strip().splitlines()[-1])["promoted"] is True
    aliased = rest(url, "/api/2.0/mlflow/registered-models/alias", name="door", alias="production")["model_version"]
    assert aliased["version"] == "1" and aliased["run_id"] == run_id

    # it is PostgreSQL that holds the run and the registry, and the server's own folder the files
    [(artifact_uri,)] = sql(backend_uri, "SELECT artifact_uri FROM runs WHERE run_uuid = %s", run_id)
    assert sql(backend_uri, "SELECT name, alias, version FROM registered_model_aliases") == [("door", "production", 1)]
    assert artifact_uri.startswith("mlflow-artifacts:/")
    served = folder / "artifacts" / artifact_uri.removeprefix("mlflow-artifacts:/")
    assert (served / "checkpoints" / "step_00000002" / "policy" / "policy.json").is_file()
    assert (served / "deployments" / "step_00000002-int8" / "deployment.json").is_file()

    # the backup of docs/deploy.md: pg_dump, then pg_restore into a new database made by the script
    dump = folder / "mlflow.dump"
    tools = {"env": postgres.admin_env(), "capture_output": True, "text": True, "timeout": 120}
    dumped = subprocess.run(["pg_dump", "--format=custom", f"--file={dump}", libpq_uri(backend_uri)], **tools)
    assert dumped.returncode == 0, dumped.stderr
    made = create_database(postgres, "mlflow_restored", password="restored-password")
    assert made.returncode == 0, made.stderr
    restored = made.stdout.strip().removeprefix("MLFLOW_BACKEND_STORE_URI=")
    done = subprocess.run(["pg_restore", "--no-owner", "--role=mlflow_restored", "--dbname", libpq_uri(restored),
                           str(dump)], **tools)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert sql(restored, "SELECT name, alias, version FROM registered_model_aliases") == [("door", "production", 1)]
    assert sql(restored, "SELECT artifact_uri FROM runs WHERE run_uuid = %s", run_id) == [(artifact_uri,)]


def test_the_database_script_refuses_a_password_it_cannot_put_in_a_uri(postgres):
    made = create_database(postgres, "mlflow_bad", password="it's")
    assert made.returncode == 2 and made.stdout == "" and made.stderr.count("\n") == 1, made.stderr
    assert "MLFLOW_DB_PASSWORD" in made.stderr
    listed = subprocess.run(["psql", "-XAtc", "SELECT rolname FROM pg_roles WHERE rolname = 'mlflow_bad'"],
                            env=postgres.admin_env(), capture_output=True, text=True, timeout=30)  # fmt: skip
    assert listed.returncode == 0 and listed.stdout == ""


@pytest.mark.slow  # the team server's start, when run alone
def test_a_server_on_a_database_at_another_schema_version_refuses_to_start_in_one_line(team_server, tmp_path):
    _, _, backend_uri = team_server
    [(current,)] = sql(backend_uri, "SELECT version_num FROM alembic_version")
    # the team database as an older MLflow left it (the running server does not look again)
    sql(backend_uri, "UPDATE alembic_version SET version_num = %s", OLD_SCHEMA)
    try:
        server = start_mlflow(env_file(tmp_path, backend_uri, free_port()), tmp_path / "server.log")
        try:
            code = server.wait(timeout=120)
        finally:
            stop_process_group(server)
        assert sql(backend_uri, "SELECT version_num FROM alembic_version") == [(OLD_SCHEMA,)]  # left as it was
    finally:
        sql(backend_uri, "UPDATE alembic_version SET version_num = %s", current)
    said = (tmp_path / "server.log").read_text()
    assert code == 3 and said.count("\n") == 1, said[-3000:]
    assert f"is at schema version {OLD_SCHEMA}, but MLflow" in said and "mlflow db upgrade" in said
    assert urllib.parse.urlsplit(backend_uri).password not in said


def test_a_server_whose_database_refuses_its_password_stops_in_one_line(postgres, tmp_path):
    made = create_database(postgres, "mlflow_locked", password="the-right-one")
    assert made.returncode == 0, made.stderr
    wrong = made.stdout.strip().removeprefix("MLFLOW_BACKEND_STORE_URI=").replace("the-right-one", "a-wrong-one")
    server = start_mlflow(env_file(tmp_path, wrong, free_port()), tmp_path / "server.log")
    try:
        code = server.wait(timeout=120)
    finally:
        stop_process_group(server)
    said = (tmp_path / "server.log").read_text()
    assert code == 1 and said.count("\n") == 1, said[-3000:]
    assert 'password authentication failed for user "mlflow_locked"' in said and "a-wrong-one" not in said
    assert sql(made.stdout.strip().removeprefix("MLFLOW_BACKEND_STORE_URI="), "SELECT count(*) FROM pg_tables "
               "WHERE schemaname = 'public'") == [(0,)]  # fmt: skip


def test_an_unreachable_tracking_server_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    store = write_store(tmp_path / "store.zarr", episodes=1)
    before = sorted(p.name for p in tmp_path.iterdir())
    url = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    code = main(["train", "--store", str(store), "--config", "state", "--steps", "2", "--batch-size", "8",
                 *sets(STATE_TINY), "--tracking-uri", url])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err == f"error: cannot reach the MLflow tracking server at {url}: Connection refused\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_database_at_another_schema_version_is_refused_in_one_line_and_left_alone(
    tmp_path, monkeypatch, capsys, new_mlflow_db
):
    monkeypatch.chdir(tmp_path)
    # this MLflow's tables, made in another process: MLflow keeps each database it opened open
    database = new_mlflow_db(tmp_path)
    with sqlite3.connect(database) as db:
        db.execute("UPDATE alembic_version SET version_num = ?", (OLD_SCHEMA,))
    written = hashlib.sha256(database.read_bytes()).hexdigest()
    store = write_store(tmp_path / "store.zarr", episodes=1)
    code = main(["train", "--store", str(store), "--config", "state", "--steps", "2", "--batch-size", "8",
                 *sets(STATE_TINY), "--tracking-uri", f"sqlite:///{database}"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert f"is at schema version {OLD_SCHEMA}, but MLflow" in err and "mlflow db upgrade" in err
    assert hashlib.sha256(database.read_bytes()).hexdigest() == written
