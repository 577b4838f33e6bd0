#!/bin/sh
# Start the doorpass MLflow tracking server in the foreground, configured by an env file
# (default /etc/doorpass/mlflow.env). Clients log artifacts through the server (mlflow-artifacts:),
# so trainers and evaluators need no credentials of the artifact store.
set -eu
ENV_FILE="${1:-/etc/doorpass/mlflow.env}"
set -a; . "$ENV_FILE"; set +a
# A database at another schema version is refused in one line (exit 3) before the server starts.
python3 "$(dirname "$0")/check-schema.py" "$MLFLOW_BACKEND_STORE_URI"
exec mlflow server \
    --backend-store-uri "$MLFLOW_BACKEND_STORE_URI" \
    --artifacts-destination "$MLFLOW_ARTIFACTS_DESTINATION" \
    --serve-artifacts \
    --host "$MLFLOW_HOST" \
    --port "$MLFLOW_PORT" \
    --workers "$MLFLOW_WORKERS" \
    --allowed-hosts "$MLFLOW_ALLOWED_HOSTS" \
    ${MLFLOW_APP_NAME:+--app-name "$MLFLOW_APP_NAME"}
