#!/bin/sh
# Create the role and the database of the doorpass MLflow tracking server on PostgreSQL, and print
# the MLFLOW_BACKEND_STORE_URI line for mlflow.env (the only thing written to stdout).
#
#   sudo -u postgres deploy/mlflow/create-database.sh [ROLE [DATABASE]]      # default: mlflow mlflow
#
# Run it as a PostgreSQL superuser; it connects the way psql does (PGHOST, PGPORT, PGUSER). The
# role's password is $MLFLOW_DB_PASSWORD, else a new random one. Run again, it keeps the role and
# the database (and every table in it) and sets the role's password. MLflow creates its own tables
# when its server first starts.
set -eu
ROLE="${1:-mlflow}"
DATABASE="${2:-$ROLE}"
PASSWORD="${MLFLOW_DB_PASSWORD:-$(head -c 18 /dev/urandom | base64 | tr '+/' '-_')}"

# The names and the password go into SQL and into a URI unquoted: keep them to safe characters.
case "$ROLE" in '' | *[!a-z0-9_]*) echo "create-database.sh: role '$ROLE': use lowercase letters, digits and _" >&2; exit 2 ;; esac
case "$DATABASE" in '' | *[!a-z0-9_]*) echo "create-database.sh: database '$DATABASE': use lowercase letters, digits and _" >&2; exit 2 ;; esac
case "$PASSWORD" in '' | *[!A-Za-z0-9._~-]*) echo "create-database.sh: MLFLOW_DB_PASSWORD: use letters, digits and . _ ~ - only" >&2; exit 2 ;; esac

# The SQL goes through stdin, so the password is never on a command line (ps shows those).
psql -X -q -v ON_ERROR_STOP=1 -d postgres <<SQL
\set role '$ROLE'
\set database '$DATABASE'
\set password '$PASSWORD'
SELECT format('CREATE ROLE %I LOGIN', :'role') WHERE NOT EXISTS (SELECT FROM pg_roles WHERE rolname = :'role') \gexec
ALTER ROLE :"role" WITH LOGIN PASSWORD :'password';
SELECT format('CREATE DATABASE %I OWNER %I TEMPLATE template0 ENCODING %L', :'database', :'role', 'UTF8')
    WHERE NOT EXISTS (SELECT FROM pg_database WHERE datname = :'database') \gexec
REVOKE ALL ON DATABASE :"database" FROM PUBLIC;
SQL

HOST="${PGHOST:-127.0.0.1}"
case "$HOST" in /*) HOST=127.0.0.1 ;; esac  # a socket folder: the server's clients come over TCP
echo "MLFLOW_BACKEND_STORE_URI=postgresql+psycopg2://$ROLE:$PASSWORD@$HOST:${PGPORT:-5432}/$DATABASE"
