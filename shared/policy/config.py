"""Policy configurations: one dataclass per policy, the paper's values as defaults.

Every policy reads the same observation/action layout (:class:`PolicyConfig`): ``n_obs_steps``
(T_o) observations condition a predicted chunk of ``horizon`` (T_p) actions whose first entry is the
action of the oldest observed step, so the current step's action sits at index ``T_o - 1`` and
``n_action_steps`` (T_a) actions from there are executed before the next prediction (the
diffusion_policy convention, which is also how :mod:`doorpass.data.windows` samples windows).

Named presets live in ``configs/policy/<name>.yaml`` as ``type: <policy name>`` plus ``params:``
(the fields of that policy's config class); :func:`doorpass.policy.load_policy_config` reads them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from doorpass.config import config_to_dict
from doorpass.errors import ConfigError
from doorpass.layout import ACTION_NAMES, CAMERAS, PRIVILEGED_NAMES, STATE_NAMES


@dataclass
class ColorJitterConfig:
    """Photometric augmentation in training (evaluation sees frames as they are): per camera per
    window one draw shared by its T_o frames, as the random crop is. Brightness, contrast and
    saturation factors are drawn uniformly from [1 - x, 1 + x], the hue rotation from [-x, x] of a
    full turn of the colour wheel; 0 turns each off."""

    brightness: float = 0.0
    contrast: float = 0.0
    saturation: float = 0.0
    hue: float = 0.0
    """Fraction of a turn, at most 0.5."""

    def __post_init__(self) -> None:
        for name in ("brightness", "contrast", "saturation"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"policy: encoder.color_jitter.{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.hue <= 0.5:
            raise ConfigError(f"policy: encoder.color_jitter.hue must be in [0, 0.5], got {self.hue}")

    @property
    def enabled(self) -> bool:
        return any((self.brightness, self.contrast, self.saturation, self.hue))


@dataclass
class EncoderConfig:
    """Per-camera image encoder: backbone, input preprocessing, feature size."""

    backbone: Literal["resnet18", "convnet"] = "resnet18"
    """``resnet18``: torchvision's ResNet-18 (the paper); ``convnet``: a small CNN for CPU presets."""
    share_across_cameras: bool = False
    """One encoder for all cameras (the paper's failing ablation) instead of one per camera."""
    pretrained_path: str | None = None
    """Local torchvision-format ResNet-18 state dict (``.pth`` or ``.safetensors``) that a fresh
    policy starts from, keeping ResNet's BatchNorm; ``None`` trains from scratch with GroupNorm in
    place of every BatchNorm."""
    resize_shape: tuple[int, int] | None = None
    """(H, W) pixels the stored frame is resized to before cropping; ``None`` keeps it."""
    crop_shape: tuple[int, int] | None = (162, 216)
    """(H, W) pixels of the random crop (training) / centre crop (evaluation); ``None`` disables.
    The paper gives no size; 90 % of each side is what diffusion_policy's image policies crop."""
    color_jitter: ColorJitterConfig = field(default_factory=ColorJitterConfig)
    """Training-only photometric augmentation; off by default (the paper names none)."""
    feature_dim: int | None = None
    """Per-camera feature size d_cam after a linear projection; ``None`` keeps the pooled backbone
    output (512 for ResNet-18; the flattened feature map for the CNN; 2 K for keypoints)."""
    spatial_softmax_keypoints: int | None = None
    """K: pool the backbone's feature map into K keypoints instead (LeRobot's diffusion policy, K =
    32): a 1x1 conv to K maps, a softmax over each map's positions, and each map's expected (x, y)
    position in [-1, 1], so 2 K features per camera. ``None``: global average pooling (ResNet-18)
    or flattening (small CNN). Diffusion policies only (ACT attends over the feature map itself)."""
    convnet_channels: tuple[int, ...] = (32, 64, 128, 128)
    """Channels of the stride-2 conv layers of the ``convnet`` backbone."""
    group_norm_groups: int = 16
    """Groups of the GroupNorm layers that replace BatchNorm (ResNet) or follow each conv (CNN)."""

    def __post_init__(self) -> None:
        if self.spatial_softmax_keypoints is not None and self.spatial_softmax_keypoints < 1:
            raise ConfigError(
                f"policy: encoder.spatial_softmax_keypoints must be >= 1, got {self.spatial_softmax_keypoints}"
            )


@dataclass
class PolicyConfig:
    """What every policy shares: horizons, inputs and normalization. Subclasses add the model."""

    name: ClassVar[str] = ""
    """Registry name of the policy this config builds (``diffusion``, ``act``)."""
    inference_fields: ClassVar[tuple[str, ...]] = ()
    """Fields that change only how a trained policy is run, not its weights: a checkpoint may be
    loaded with other values of these."""

    n_obs_steps: int = 3
    """T_o: observation steps the policy conditions on."""
    horizon: int = 16
    """T_p: actions predicted per chunk (starting at the oldest observed step)."""
    n_action_steps: int = 8
    """T_a: actions executed per chunk, starting at the current step (index ``T_o - 1``)."""
    cameras: tuple[str, ...] = CAMERAS
    """Cameras fed to the policy, in this order; empty for a state-only policy."""
    image_shape: tuple[int, int] = (180, 240)
    """(H, W) pixels of the stored frames the policy accepts."""
    use_privileged: bool = False
    """Also condition on the simulator's privileged state (door, handle): the ``state`` preset."""
    relative_positions: bool = False
    """Predict the lift and arm joint targets as offsets from their measured positions at the
    current step (T_o - 1), so the normalized range of a target is that of its chunk's motion, not
    of the whole workspace: the same normalized error is a much smaller error in radians. Base
    velocities and grippers stay absolute. Callers still pass and get absolute actions."""
    normalization: Literal["min_max", "mean_std"] = "min_max"
    """How state, privileged state and action are normalized from the dataset statistics:
    ``min_max`` maps [min, max] to [-1, 1]; ``mean_std`` subtracts the mean, divides by the std."""
    encoder: EncoderConfig = field(default_factory=EncoderConfig)

    def __post_init__(self) -> None:
        if self.n_obs_steps < 1 or self.n_action_steps < 1:
            raise ConfigError("policy: n_obs_steps and n_action_steps must be >= 1")
        if self.horizon < self.n_obs_steps - 1 + self.n_action_steps:
            raise ConfigError(
                f"policy: horizon ({self.horizon}) must cover n_obs_steps - 1 + n_action_steps "
                f"({self.n_obs_steps - 1 + self.n_action_steps})"
            )
        unknown = [c for c in self.cameras if c not in CAMERAS]
        if unknown:
            raise ConfigError(f"policy: unknown camera '{unknown[0]}' (known: {', '.join(CAMERAS)})")
        crop = self.encoder.crop_shape
        source = self.encoder.resize_shape or self.image_shape
        if crop is not None and (crop[0] > source[0] or crop[1] > source[1]):
            raise ConfigError(f"policy: encoder.crop_shape {crop} is larger than the image {source}")

    @property
    def state_dim(self) -> int:
        """D_s: proprioceptive state size (:data:`doorpass.layout.STATE_NAMES`)."""
        return len(STATE_NAMES)

    @property
    def privileged_dim(self) -> int:
        """D_p: privileged state size when used, else 0."""
        return len(PRIVILEGED_NAMES) if self.use_privileged else 0

    @property
    def action_dim(self) -> int:
        """D_a: action size (:data:`doorpass.layout.ACTION_NAMES`)."""
        return len(ACTION_NAMES)

    @property
    def current_index(self) -> int:
        """Index of the current step's action in a predicted chunk: ``T_o - 1``."""
        return self.n_obs_steps - 1

    def architecture(self) -> dict[str, Any]:
        """The fields that decide the weights' shapes and meaning, as plain data: everything but
        :attr:`inference_fields`; of ``encoder.pretrained_path`` only whether one was used."""
        plain = config_to_dict(self)
        for name in self.inference_fields:
            plain.pop(name)
        plain["encoder"]["pretrained_path"] = self.encoder.pretrained_path is not None
        return plain


@dataclass
class DiffusionConfig(PolicyConfig):
    """The paper's diffusion policy: ResNet-18 per camera, FiLM 1D U-Net, DDPM training, DDIM inference."""

    name: ClassVar[str] = "diffusion"
    inference_fields: ClassVar[tuple[str, ...]] = ("num_inference_steps",)

    down_dims: tuple[int, ...] = (256, 512, 1024)
    """Channels of the U-Net levels (each halves the temporal length but the last)."""
    kernel_size: int = 5
    """Temporal kernel of the U-Net's Conv1d blocks."""
    n_groups: int = 8
    """GroupNorm groups in the U-Net blocks."""
    diffusion_step_embed_dim: int = 256
    """Size of the sinusoidal embedding of the denoising step k (then an MLP)."""
    num_train_timesteps: int = 100
    """K: DDPM forward steps used in training."""
    num_inference_steps: int = 10
    """DDIM denoising steps at inference, spread evenly over the same K-step schedule."""
    prediction_type: Literal["epsilon", "sample"] = "epsilon"
    """What the U-Net predicts: the added noise (the paper) or the clean chunk."""
    beta_schedule: Literal["cosine", "linear"] = "cosine"
    """Noise schedule; ``cosine`` is the squared-cosine schedule of Nichol & Dhariwal."""
    clip_sample: bool = True
    """Clip the predicted clean action to [-1, 1] (the normalized range) at each denoising step."""
    mask_padded_actions: bool = False
    """Leave edge-padded actions out of the loss (diffusion_policy keeps them; so do we by default)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.num_inference_steps < 1 or self.num_inference_steps > self.num_train_timesteps:
            raise ConfigError(
                f"policy: num_inference_steps ({self.num_inference_steps}) must be in "
                f"[1, num_train_timesteps = {self.num_train_timesteps}]"
            )
        if not self.down_dims:
            raise ConfigError("policy: down_dims must name at least one level")
        if self.horizon % 2 ** (len(self.down_dims) - 1):
            raise ConfigError(
                f"policy: horizon ({self.horizon}) must be divisible by 2^(len(down_dims) - 1) "
                f"= {2 ** (len(self.down_dims) - 1)}"
            )


@dataclass
class ACTConfig(PolicyConfig):
    """ACT (Zhao et al. 2023): CVAE over action chunks with a transformer encoder-decoder."""

    name: ClassVar[str] = "act"
    inference_fields: ClassVar[tuple[str, ...]] = ("temporal_ensemble_coeff",)

    n_obs_steps: int = 1
    horizon: int = 16
    n_action_steps: int = 8
    normalization: Literal["min_max", "mean_std"] = "mean_std"
    dim_model: int = 256
    """Transformer width."""
    n_heads: int = 8
    dim_feedforward: int = 1024
    n_encoder_layers: int = 4
    n_decoder_layers: int = 1
    """ACT's reference code builds 7 decoder layers but only uses the first; we build one."""
    n_vae_encoder_layers: int = 4
    latent_dim: int = 32
    """Size of the CVAE latent z."""
    kl_weight: float = 10.0
    dropout: float = 0.1
    temporal_ensemble_coeff: float | None = 0.01
    """Temporal ensembling at inference: query every step and average overlapping chunks with
    weights exp(-coeff * i), i = 0 for the oldest prediction; ``None`` executes T_a-step chunks."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.n_obs_steps != 1:
            raise ConfigError("policy: ACT conditions on the current observation only (n_obs_steps: 1)")
        if self.encoder.spatial_softmax_keypoints is not None:
            raise ConfigError(
                "policy: ACT attends over the camera feature maps; encoder.spatial_softmax_keypoints does not apply"
            )
        if self.dim_model % self.n_heads:
            raise ConfigError(f"policy: dim_model ({self.dim_model}) must be divisible by n_heads ({self.n_heads})")


@dataclass
class PolicySpec:
    """A policy preset as written in YAML: which policy, and its config's fields."""

    type: str = "diffusion"
    """Registry name (:func:`doorpass.policy.registry.available_policies`)."""
    params: dict[str, Any] = field(default_factory=dict)
    """Fields of that policy's config class; missing ones take the paper's defaults."""
