"""Feature extractors for pixel observations, named in a config's
``policy_kwargs.features_extractor_class`` (looked up in :data:`FEATURE_EXTRACTORS`,
never evaluated): SB3's ``nature_cnn`` (``NatureCNN``) or ``small_cnn``
(:class:`SmallCNN`), a smaller network sized for 64 x 64 frames on a CPU."""

from __future__ import annotations

# SmallCNN is made by the module's __getattr__ on first use (it subclasses SB3's torch class)
__all__ = ["SmallCNN", "FEATURE_EXTRACTORS", "features_extractor"]  # noqa: F822

FEATURE_EXTRACTORS = ("nature_cnn", "small_cnn", "flatten")


def _small_cnn_class():
    import torch
    from stable_baselines3.common.preprocessing import is_image_space
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
    from torch import nn

    class SmallCNN(BaseFeaturesExtractor):
        """Two convolutions and a linear layer for ``(C, H, W)`` frames (SB3 hands them
        channels first, scaled to [0, 1]): 4 x 4 stride 4 (``channels[0]``: each 4 x 4
        patch on its own), 3 x 3 stride 2 (``channels[1]``), ReLU after each, flattened
        to ``features_dim`` (ReLU). At 64 x 64 the feature maps are 16 and 7 pixels
        across. Measured on one CPU thread, 12 channels of 64 x 64, a PPO-style update
        (forward and backward, Adam) costs 0.45 ms a sample against ``NatureCNN``'s 1.1
        ms (its 8 x 8 stride 4 convolution, three layers and 512 features)."""

        def __init__(self, observation_space, features_dim: int = 128,
                     channels: tuple[int, int] = (16, 32)):
            super().__init__(observation_space, features_dim)
            if not is_image_space(observation_space, check_channels=False, normalized_image=False):
                raise ValueError("small_cnn takes image observations (uint8 frames, "
                                 f"e.g. observation: pixels), got {observation_space}")
            c = list(channels)
            if len(c) != 2 or any(isinstance(k, bool) or not isinstance(k, int) or k < 1 for k in c):
                raise ValueError(f"small_cnn channels must be two integers >= 1, got {channels!r}")
            n_in = observation_space.shape[0]
            self.cnn = nn.Sequential(
                nn.Conv2d(n_in, c[0], 4, stride=4), nn.ReLU(),
                nn.Conv2d(c[0], c[1], 3, stride=2), nn.ReLU(),
                nn.Flatten(),
            )
            with torch.no_grad():
                n_flat = self.cnn(torch.as_tensor(observation_space.sample()[None]).float()).shape[1]
            self.linear = nn.Sequential(nn.Linear(n_flat, features_dim), nn.ReLU())

        def forward(self, observations):
            return self.linear(self.cnn(observations.contiguous()))

    return SmallCNN


def __getattr__(name):
    if name == "SmallCNN":  # made on first use: it subclasses SB3's (torch) base class
        cls = _small_cnn_class()
        globals()["SmallCNN"] = cls
        return cls
    raise AttributeError(name)


def features_extractor(name: str):
    """The class a config's ``features_extractor_class`` names."""
    if name == "small_cnn":
        from . import cnn

        return cnn.SmallCNN
    from stable_baselines3.common.torch_layers import FlattenExtractor, NatureCNN

    if name == "nature_cnn":
        return NatureCNN
    if name == "flatten":
        return FlattenExtractor
    raise ValueError(f"features_extractor_class must be one of {', '.join(FEATURE_EXTRACTORS)}, "
                     f"got {name!r}")
