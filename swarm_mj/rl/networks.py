"""Networks of the paper (sec. 4.3) plus the pixel encoder for the camera-only actor.

Actor: features -> 128 -> 128 -> 64, then a mean head and (SAC only) a log-std head, LeakyReLU.
Critic: state + action -> 128 -> 128 -> 64 -> 32 -> 1, LeakyReLU. The twin critic is ONE module whose
layers hold stacked weights, so both Q-values come out of one batched matmul per layer (torch.baddbmm).
Optionally (not in the paper) each hidden layer of the critic is layer-normalised before its LeakyReLU,
as RLPD (Ball et al. 2023) does to keep Q bounded when many updates are made per env step.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

ACTOR_HIDDEN = (128, 128, 64)
CRITIC_HIDDEN = (128, 128, 64, 32)
ENCODER_CHANNELS = (32, 64, 64)  # Nature DQN's convolutions
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
PIXEL_KEYS = ("gray", "depth")


def mlp(in_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(in_dim, width), nn.LeakyReLU()]
        in_dim = width
    return nn.Sequential(*layers)


class EnsembleLinear(nn.Module):
    """`n` independent Linear layers applied in one batched matmul: (n, B, in) -> (n, B, out)."""

    def __init__(self, n: int, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, in_dim, out_dim))
        self.bias = nn.Parameter(torch.empty(n, 1, out_dim))
        bound = 1.0 / math.sqrt(in_dim)  # nn.Linear's default init, per member
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class EnsembleLayerNorm(nn.Module):
    """LayerNorm over the features of each of `n` members, with per-member gain and bias: (n, B, d)."""

    def __init__(self, n: int, dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(n, 1, dim))
        self.bias = nn.Parameter(torch.zeros(n, 1, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.addcmul(self.bias, F.layer_norm(x, x.shape[-1:]), self.weight)


class Critic(nn.Module):
    """`n_q` Q-functions (2 for SAC's twin critic, 1 for DDPG) evaluated together; returns (n_q, B)."""

    def __init__(self, state_dim: int, act_dim: int, n_q: int = 2, hidden: tuple[int, ...] = CRITIC_HIDDEN,
                 layer_norm: bool = False) -> None:
        super().__init__()
        self.n_q = n_q
        dims = (state_dim + act_dim, *hidden, 1)
        self.layers = nn.ModuleList(EnsembleLinear(n_q, a, b) for a, b in zip(dims[:-1], dims[1:]))
        self.norms = nn.ModuleList(EnsembleLayerNorm(n_q, width) for width in hidden) if layer_norm else None

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([state, action], dim=-1).unsqueeze(0).expand(self.n_q, -1, -1)
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                if self.norms is not None:
                    x = self.norms[i](x)
                x = F.leaky_relu(x)
        return x.squeeze(-1)


_PACKED = {2: torch.int16, 4: torch.int32, 8: torch.int64}  # a pixel's channels, by bytes, as one integer


def random_shift(x: torch.Tensor, pad: int = 4) -> torch.Tensor:
    """DrQ augmentation: replicate-pad by `pad`, crop back at a random integer offset per image.
    Clamped row and column indices (clamping IS replicate padding), applied as a gather of whole rows
    and then one of columns within them: a pixel's channels (gray+depth, 2 bytes) move as one int16.
    About 2.4x cheaper on CPU than one gather of single pixels by flat index (itself ~10x cheaper than
    grid_sample); one gather over a trailing axis of 1 would serve both branches but costs 1.4x more.
    Returns (n, c, h, w), channels-last in memory."""
    n, c, h, w = x.shape
    shift = torch.randint(-pad, pad + 1, (n, 2), device=x.device)
    rows = (torch.arange(h, device=x.device) + shift[:, :1]).clamp_(0, h - 1)  # (n, h)
    cols = (torch.arange(w, device=x.device) + shift[:, 1:]).clamp_(0, w - 1)  # (n, w)
    pixels = x.permute(0, 2, 3, 1).contiguous()  # (n, h, w, c): free for the encoder's channels-last stack
    packed = _PACKED.get(c * x.element_size())
    if packed is not None:  # one integer a pixel
        pixels = pixels.view(packed).squeeze(-1)
    pixels = pixels[torch.arange(n, device=x.device)[:, None], rows]  # whole rows: (n, h, w[, c])
    index = cols[:, None, :].expand(n, h, w)
    if packed is None:  # channels that do not fill one integer: gather them as a trailing axis
        return pixels.gather(2, index[..., None].expand(n, h, w, c)).permute(0, 3, 1, 2)
    return pixels.gather(2, index).unsqueeze(-1).view(x.dtype).permute(0, 3, 1, 2)


class PixelEncoder(nn.Module):
    """Nature-DQN strided convs over the stacked gray+depth frames (uint8 in, scaled here), then a
    Linear + LayerNorm to `feature_dim`. The flatten width is measured with a dummy forward, so any
    camera size works (64 x 64 default, the paper's 224 x 224 too)."""

    def __init__(self, image_hw: tuple[int, int], in_channels: int = 2, feature_dim: int = 64, augment: bool = False,
                 channels: tuple[int, int, int] = ENCODER_CHANNELS) -> None:
        super().__init__()
        self.image_hw = tuple(image_hw)
        self.augment = augment
        c1, c2, c3 = channels
        self.convs = nn.Sequential(
            nn.Conv2d(in_channels, c1, 8, stride=4), nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            flat = self.convs(torch.zeros(1, in_channels, *self.image_hw)).shape[1]
        self.head = nn.Sequential(nn.Linear(flat, feature_dim), nn.LayerNorm(feature_dim))
        self.feature_dim = feature_dim
        self.to(memory_format=torch.channels_last)

    def stack(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B, H, W) uint8 gray and depth -> (B, 2, H, W) uint8, channels-last; a gray image of a
        different size (the paper's 720 x 540 vs 224 x 224 depth) is area-resized to the depth size."""
        planes = []
        for key in PIXEL_KEYS:
            x = obs[key]
            if tuple(x.shape[-2:]) != self.image_hw:
                x = F.interpolate(x.unsqueeze(1).float(), size=self.image_hw, mode="area").squeeze(1).to(torch.uint8)
            planes.append(x)
        return torch.stack(planes, dim=-1).permute(0, 3, 1, 2)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        x = self.stack(obs)
        if self.augment and self.training:
            x = random_shift(x)  # on uint8: a quarter of the bytes to move
        x = x.float().div_(255.0).contiguous(memory_format=torch.channels_last)
        return self.head(self.convs(x))


class Actor(nn.Module):
    """Shared per-drone policy. State mode reads `state`; pixel mode encodes gray+depth and joins the
    features with `proprio`. Returns the pre-tanh mean and (stochastic only) the clamped log-std."""

    def __init__(self, obs_shapes: dict[str, tuple[int, ...]], act_dim: int, stochastic: bool,
                 feature_dim: int = 64, augment: bool = False, hidden: tuple[int, ...] = ACTOR_HIDDEN,
                 encoder_channels: tuple[int, int, int] = ENCODER_CHANNELS) -> None:
        super().__init__()
        self.pixels = all(k in obs_shapes for k in PIXEL_KEYS)
        if self.pixels:
            self.encoder: PixelEncoder | None = PixelEncoder(obs_shapes["depth"][-2:], len(PIXEL_KEYS), feature_dim, augment,
                                                                 encoder_channels)
            self.vector_key = "proprio"
            in_dim = self.encoder.feature_dim + obs_shapes["proprio"][-1]
        else:
            self.encoder = None
            self.vector_key = "state"
            in_dim = obs_shapes["state"][-1]
        self.trunk = mlp(in_dim, hidden)
        self.mean = nn.Linear(hidden[-1], act_dim)
        self.log_std = nn.Linear(hidden[-1], act_dim) if stochastic else None

    @property
    def obs_keys(self) -> tuple[str, ...]:
        return (*PIXEL_KEYS, "proprio") if self.pixels else ("state",)

    @property
    def feature_width(self) -> int:
        """Width of `features`: the encoder output plus proprio (pixels), or the state."""
        return self.trunk[0].in_features

    def features(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """What the trunk reads: encoded images joined with proprio (pixels), or the state itself."""
        x = obs[self.vector_key]
        if self.encoder is not None:
            x = torch.cat([self.encoder(obs), x], dim=-1)
        return x

    def forward(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor | None]:
        return self.head(self.features(obs))

    def head(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        h = self.trunk(x)
        if self.log_std is None:
            return self.mean(h), None
        return self.mean(h), self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)


def tanh_log_abs_det(u: torch.Tensor) -> torch.Tensor:
    """log(1 - tanh(u)^2) written as 2 (log 2 - u - softplus(-2u)): no 1 - tanh^2 cancellation at |u| >> 1."""
    return 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))


def squashed_sample(mean: torch.Tensor, log_std: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterised sample a = tanh(u), u ~ N(mean, std), and its log-prob summed over action dims."""
    std = log_std.exp()
    noise = torch.randn_like(mean)
    u = mean + std * noise
    log_normal = -0.5 * noise.pow(2) - log_std - 0.5 * math.log(2.0 * math.pi)
    return torch.tanh(u), (log_normal - tanh_log_abs_det(u)).sum(-1)
