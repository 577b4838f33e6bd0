"""The services: thin processes around the library (collector, trainer, evaluator, robot_gateway)."""
