-- One role and one database for MLflow's tracking and model registry tables.
-- Run as the postgres superuser: sudo -u postgres psql -f setup-postgres.sql
-- MLflow creates and migrates its tables itself on first start (or: mlflow db upgrade URI).
CREATE ROLE mlflow WITH LOGIN PASSWORD 'CHANGE_ME';
CREATE DATABASE mlflow OWNER mlflow ENCODING 'UTF8';
