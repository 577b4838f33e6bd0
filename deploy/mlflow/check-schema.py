"""Refuse, in one line and with exit status 3, a tracking database at another schema version.

    python3 deploy/mlflow/check-schema.py DATABASE_URI

run-mlflow-server.sh runs it before ``mlflow server``, which would otherwise print a traceback and,
under systemd, be restarted in a loop (mlflow-server.service does not restart on status 3). A
database without MLflow's tables passes: the server creates them on its first start. A database
that cannot be opened exits 1 (under systemd, tried again). Nothing is written to the database.
"""

import importlib.metadata
import importlib.util
import sys
from pathlib import Path

import sqlalchemy
from alembic.script import ScriptDirectory

SCHEMA_MISMATCH = 3


def main(uri: str) -> int:
    engine = sqlalchemy.create_engine(uri)
    shown = engine.url.render_as_string(hide_password=True)
    try:
        with engine.connect() as connection:
            if not sqlalchemy.inspect(connection).has_table("alembic_version"):
                return 0
            found = connection.execute(sqlalchemy.text("SELECT version_num FROM alembic_version")).scalar()
    except sqlalchemy.exc.SQLAlchemyError as error:
        reason = (str(error.orig) if getattr(error, "orig", None) else str(error)).strip().splitlines()[0]
        print(f"check-schema: cannot open the MLflow database at {shown}: {reason}", file=sys.stderr)
        return 1
    finally:
        engine.dispose()
    # This MLflow's newest revision: the head of the migrations it ships (what it checks at start).
    # (found without importing mlflow, which takes seconds)
    migrations = Path(importlib.util.find_spec("mlflow").origin).parent / "store" / "db_migrations"
    expected = ScriptDirectory(str(migrations)).get_current_head()
    if found == expected:
        return 0
    print(
        f"check-schema: the MLflow database at {shown} is at schema version {found}, but MLflow "
        f"{importlib.metadata.version('mlflow')} uses {expected}: back it up and `mlflow db upgrade` it if it is older, "
        "or run the MLflow that wrote it",
        file=sys.stderr,
    )
    return SCHEMA_MISMATCH


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
