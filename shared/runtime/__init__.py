"""Running a trained policy: loading it for inference and adapting it to the robot's interface.

Used by every consumer of a trained policy (the evaluator's simulated rollouts now; the gateway
and the simulated robot later), so observations reach a policy, and its actions leave it, one way.
"""

from doorpass.runtime.adapter import PolicyAdapter, PolicyFitError, PolicyModeError, policy_observation
from doorpass.runtime.loading import load_for_inference
from doorpass.runtime.predictor import ChunkPredictor, TorchPredictor

__all__ = [
    "ChunkPredictor",
    "PolicyAdapter", "PolicyFitError", "PolicyModeError", "load_for_inference", "policy_observation",
    "TorchPredictor",
]
