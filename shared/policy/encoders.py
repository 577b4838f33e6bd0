"""Image encoders: uint8 camera frames -> feature maps -> per-camera feature vectors.

N below is any flattened batch (B * T_o frames of one camera).
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors.torch import load_file
from torch import Tensor, nn

from doorpass.errors import DoorpassError
from doorpass.policy.config import ColorJitterConfig, EncoderConfig

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


class PretrainedWeightsError(DoorpassError):
    """A local pretrained-weights file is missing, unreadable or does not fit ResNet-18."""


class FramePreprocess(nn.Module):
    """(N, 3, H, W) uint8 -> (N, 3, h, w) float: resize, random crop (training) or centre crop (eval),
    colour jitter (training, when configured), then ImageNet mean/std normalization.

    In training, each run of ``frames_per_crop`` consecutive frames (the T_o frames of one camera in
    one window) shares one crop offset and one colour jitter, as the reference implementations
    crop a window.
    """

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.resize_shape = config.resize_shape
        self.crop_shape = config.crop_shape
        self.color_jitter = config.color_jitter
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, frames: Tensor, frames_per_crop: int = 1) -> Tensor:
        x = frames.float() / 255.0
        if self.resize_shape is not None and tuple(x.shape[-2:]) != tuple(self.resize_shape):
            x = F.interpolate(x, size=self.resize_shape, mode="bilinear", align_corners=False, antialias=True)
        if self.crop_shape is not None:
            x = self._random_crop(x, frames_per_crop) if self.training else self._centre_crop(x)
        if self.training and self.color_jitter.enabled:
            x = jitter_colors(x, self.color_jitter, frames_per_crop)
        return (x - self.mean) / self.std

    def _centre_crop(self, x: Tensor) -> Tensor:
        h, w = self.crop_shape
        top = (x.shape[-2] - h) // 2
        left = (x.shape[-1] - w) // 2
        return x[..., top : top + h, left : left + w]

    def _random_crop(self, x: Tensor, frames_per_crop: int) -> Tensor:
        """One random crop offset per run of ``frames_per_crop`` frames."""
        n, _, height, width = x.shape
        h, w = self.crop_shape
        offsets = n // frames_per_crop
        top = torch.randint(0, height - h + 1, (offsets,), device=x.device).repeat_interleave(frames_per_crop)
        left = torch.randint(0, width - w + 1, (offsets,), device=x.device).repeat_interleave(frames_per_crop)
        rows = (top[:, None] + torch.arange(h, device=x.device))[:, :, None]  # (N, h, 1)
        cols = (left[:, None] + torch.arange(w, device=x.device))[:, None, :]  # (N, 1, w)
        frame = torch.arange(n, device=x.device)[:, None, None]
        return x.permute(0, 2, 3, 1)[frame, rows, cols].permute(0, 3, 1, 2)  # (N, 3, h, w)


_RGB_TO_YIQ = ((0.299, 0.587, 0.114), (0.596, -0.274, -0.322), (0.211, -0.523, 0.312))
"""RGB -> YIQ; Y (the first row, Rec. 601 luma) is the grey that contrast and saturation blend
toward, and a hue rotation turns the (I, Q) plane and keeps Y."""


def jitter_colors(x: Tensor, jitter: ColorJitterConfig, frames_per_run: int = 1) -> Tensor:
    """(N, 3, h, w) RGB in [0, 1] -> the same, each run of ``frames_per_run`` consecutive frames
    with one random brightness, contrast, saturation and hue change (in that order), clamped to
    [0, 1]. Draws from PyTorch's global generator, as the random crop does."""
    n = x.shape[0]
    runs = n // frames_per_run

    def draw(spread: float) -> Tensor:  # (N, 1, 1, 1), one value per run
        value = (torch.rand(runs, device=x.device) * 2 - 1) * spread
        return value.repeat_interleave(frames_per_run).view(n, 1, 1, 1)

    luma = torch.tensor(_RGB_TO_YIQ[0], device=x.device).view(1, 3, 1, 1)
    if jitter.brightness:
        x = x * (1 + draw(jitter.brightness))
    if jitter.contrast:
        mean = (x * luma).sum(1, keepdim=True).mean((2, 3), keepdim=True)
        x = (x - mean) * (1 + draw(jitter.contrast)) + mean
    if jitter.saturation:
        grey = (x * luma).sum(1, keepdim=True)
        x = (x - grey) * (1 + draw(jitter.saturation)) + grey
    if jitter.hue:
        angle = draw(jitter.hue).view(n) * 2 * math.pi
        cos, sin, one, zero = angle.cos(), angle.sin(), torch.ones_like(angle), torch.zeros_like(angle)
        turn = torch.stack([one, zero, zero, zero, cos, -sin, zero, sin, cos], 1).view(n, 3, 3)
        to_yiq = torch.tensor(_RGB_TO_YIQ, device=x.device)
        matrix = torch.linalg.inv(to_yiq) @ turn @ to_yiq  # (N, 3, 3)
        x = torch.einsum("nij,njhw->nihw", matrix, x)
    return x.clamp(0.0, 1.0)


def _group_norm(groups: int):
    def make(channels: int) -> nn.GroupNorm:
        return nn.GroupNorm(math.gcd(groups, channels), channels)

    return make


class ResNet18Trunk(nn.Module):
    """torchvision's ResNet-18 without its pooling and classifier: (N, 3, h, w) -> (N, 512, h/32, w/32).

    Trained from scratch (``pretrained`` False) every BatchNorm is a GroupNorm; for ImageNet weights
    the BatchNorms stay and :meth:`load_torchvision_weights` fills them.
    """

    def __init__(self, pretrained: bool, group_norm_groups: int) -> None:
        super().__init__()
        # imported here: torchvision takes seconds to import, and only this trunk needs it, so
        # processes whose policy has none (state, convnet) start that much sooner
        from torchvision.models import resnet18

        norm = None if pretrained else _group_norm(group_norm_groups)
        self.net = resnet18(weights=None, norm_layer=norm)
        self.net.fc = nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        n = self.net
        x = n.maxpool(n.relu(n.bn1(n.conv1(x))))
        return n.layer4(n.layer3(n.layer2(n.layer1(x))))

    def load_torchvision_weights(self, path: Path) -> None:
        """Load a torchvision-format ResNet-18 state dict (``.pth`` or ``.safetensors``); ``fc`` is dropped."""
        state = {k: v for k, v in _read_state_dict(path).items() if not k.startswith("fc.")}
        try:
            missing, unexpected = self.net.load_state_dict(state, strict=False)
        except RuntimeError as error:  # a tensor of the wrong shape
            detail = str(error).splitlines()[-1].strip()
            raise PretrainedWeightsError(f"{path} does not hold ResNet-18 weights ({detail})") from None
        if missing or unexpected:
            wrong = (missing or unexpected)[0]
            raise PretrainedWeightsError(f"{path} does not hold ResNet-18 weights (key '{wrong}' is off)")


def _read_state_dict(path: Path) -> dict[str, Tensor]:
    if not path.is_file():
        raise PretrainedWeightsError(f"pretrained weights file {path} does not exist")
    try:
        if path.suffix == ".safetensors":
            return load_file(str(path))
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # any unreadable file is the user's input, not a bug
        raise PretrainedWeightsError(f"cannot read pretrained weights {path}: {error}") from None
    if not isinstance(state, dict):
        raise PretrainedWeightsError(f"{path} holds a {type(state).__name__}, not a state dict")
    return state


def convnet_trunk(config: EncoderConfig) -> nn.Module:
    """A small CNN for CPU presets: stride-2 3x3 convs with GroupNorm and ReLU, (N, 3, h, w) ->
    (N, C, h/2^L, w/2^L) with C = ``convnet_channels[-1]``, L = ``len(convnet_channels)``."""
    layers: list[nn.Module] = []
    channels_in = 3
    for channels in config.convnet_channels:
        layers += [
            nn.Conv2d(channels_in, channels, kernel_size=3, stride=2, padding=1),
            _group_norm(config.group_norm_groups)(channels),
            nn.ReLU(),
        ]
        channels_in = channels
    return nn.Sequential(*layers)


class ImageBackbone(nn.Module):
    """(N, 3, H, W) uint8 frames -> (N, C, h', w') feature maps (preprocessing included)."""

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.preprocess = FramePreprocess(config)
        if config.backbone == "resnet18":
            self.trunk = ResNet18Trunk(config.pretrained_path is not None, config.group_norm_groups)
        else:
            self.trunk = convnet_trunk(config)

    def forward(self, frames: Tensor, frames_per_crop: int = 1) -> Tensor:
        """``frames_per_crop``: consecutive frames sharing one training crop (:class:`FramePreprocess`)."""
        return self.trunk(self.preprocess(frames, frames_per_crop))

    def load_pretrained(self, path: str) -> None:
        """Fill the ResNet-18 trunk from a local torchvision-format file."""
        if not isinstance(self.trunk, ResNet18Trunk):
            raise PretrainedWeightsError("pretrained weights need the resnet18 backbone, not the small CNN")
        self.trunk.load_torchvision_weights(Path(path))

    def output_shape(self, image_shape: tuple[int, int]) -> tuple[int, int, int]:
        """(C, h', w') of the feature map for stored frames of ``image_shape`` (H, W)."""
        was_training = self.training
        self.eval()
        with torch.no_grad():
            out = self(torch.zeros(1, 3, *image_shape, dtype=torch.uint8))
        self.train(was_training)
        return tuple(out.shape[1:])


class GlobalAveragePool(nn.Module):
    """(N, C, h, w) -> (N, C): the mean over positions."""

    def forward(self, maps: Tensor) -> Tensor:
        return maps.mean(dim=(2, 3))


class SpatialSoftmax(nn.Module):
    """(N, C, h, w) feature maps -> (N, 2 K) keypoints: a 1x1 conv to K maps, a softmax over each
    map's h * w positions, then each map's expected position (x along w, y along h, both spanning
    [-1, 1] from the first to the last row or column), as (x_1, y_1, ..., x_K, y_K)."""

    def __init__(self, channels: int, keypoints: int, height: int, width: int) -> None:
        super().__init__()
        self.keypoints = nn.Conv2d(channels, keypoints, kernel_size=1)
        y, x = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("positions", torch.stack([x.flatten(), y.flatten()], dim=-1), persistent=False)

    def forward(self, maps: Tensor) -> Tensor:
        attention = self.keypoints(maps).flatten(2).softmax(dim=-1)  # (N, K, h * w)
        return (attention @ self.positions).flatten(1)  # (N, K, 2) -> (N, 2 K)


class CameraEncoder(nn.Module):
    """(N, 3, H, W) uint8 -> (N, d_cam): backbone, then pooling, then an optional projection.

    Pooling: spatial-softmax keypoints when ``spatial_softmax_keypoints`` is set (LeRobot), else
    global average pooling (ResNet-18, as in diffusion_policy) or flattening (small CNN, keeps
    where things are).
    """

    def __init__(self, config: EncoderConfig, image_shape: tuple[int, int]) -> None:
        super().__init__()
        self.backbone = ImageBackbone(config)
        channels, height, width = self.backbone.output_shape(image_shape)
        if config.spatial_softmax_keypoints is not None:
            self.pool: nn.Module = SpatialSoftmax(channels, config.spatial_softmax_keypoints, height, width)
            pooled = 2 * config.spatial_softmax_keypoints
        elif config.backbone == "resnet18":
            self.pool, pooled = GlobalAveragePool(), channels
        else:
            self.pool, pooled = nn.Flatten(1), channels * height * width
        self.project = nn.Linear(pooled, config.feature_dim) if config.feature_dim is not None else nn.Identity()
        self.feature_dim = config.feature_dim if config.feature_dim is not None else pooled

    def forward(self, frames: Tensor, frames_per_crop: int = 1) -> Tensor:
        return self.project(self.pool(self.backbone(frames, frames_per_crop)))


class ObservationEncoder(nn.Module):
    """{camera: (B, T_o, 3, H, W) uint8} -> (B, T_o, n_cameras * d_cam): one encoder per camera
    (the paper) or one shared by all (``share_across_cameras``)."""

    def __init__(self, config: EncoderConfig, cameras: tuple[str, ...], image_shape: tuple[int, int]) -> None:
        super().__init__()
        self.cameras = cameras
        self.shared = config.share_across_cameras
        if self.shared:
            self.encoders = nn.ModuleDict({"shared": CameraEncoder(config, image_shape)})
        else:
            self.encoders = nn.ModuleDict({c: CameraEncoder(config, image_shape) for c in cameras})
        self.feature_dim = len(cameras) * next(iter(self.encoders.values())).feature_dim

    def forward(self, images: dict[str, Tensor]) -> Tensor:
        b, t = images[self.cameras[0]].shape[:2]
        features = []
        for camera in self.cameras:
            encoder = self.encoders["shared" if self.shared else camera]
            features.append(encoder(images[camera].flatten(0, 1), frames_per_crop=t).view(b, t, -1))
        return torch.cat(features, dim=-1)
