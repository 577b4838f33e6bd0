"""Running a trained policy: loading it for inference and adapting it to the robot's interface.

Used by every consumer of a trained policy (the evaluator's simulated rollouts now; the gateway
and the simulated robot later), so observations reach a policy, and its actions leave it, one way.
"""

from doorpass.runtime.adapter import PolicyAdapter, PolicyFitError, policy_observation
from doorpass.runtime.cached import CachedTorchPredictor, FeatureCachePredictor
from doorpass.runtime.ensemble import TemporalEnsemble
from doorpass.runtime.loading import load_for_inference, load_predictor
from doorpass.runtime.predictor import ChunkPredictor, NoObservationError, PolicyModeError, TorchPredictor

__all__ = [
    "CachedTorchPredictor", "ChunkPredictor", "FeatureCachePredictor", "NoObservationError",
    "PolicyAdapter", "PolicyFitError", "PolicyModeError", "TemporalEnsemble", "TorchPredictor",
    "load_for_inference", "load_predictor", "policy_observation",
]
