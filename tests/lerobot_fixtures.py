"""What the LeRobot parity fixtures (tests/data/lerobot/) share with the script that made them:
the vision backbone's weights are not stored (44 MB for a ResNet-18) but drawn from a seed,
here and in tests/data/lerobot/make_fixtures.py alike. Numpy only, no torch."""

from __future__ import annotations

import numpy as np

BACKBONE_PREFIX = "model.backbone."  # ACT's backbone keys in model.safetensors (the policy's state_dict)


def backbone_weights(shapes: dict[str, tuple]) -> dict[str, np.ndarray]:
    """{state_dict key: shape} of a ResNet backbone -> float32 arrays drawn in sorted key order
    from seed 7: convolutions N(0, 1 / fan_in), BatchNorm scales around 1, biases and running
    means around 0, running variances in [0.5, 1.5)."""
    rng = np.random.default_rng(7)
    out = {}
    for key in sorted(shapes):
        shape = shapes[key]
        if key.endswith("running_var"):
            value = 0.5 + rng.random(shape)
        elif key.endswith("num_batches_tracked"):
            continue
        elif len(shape) == 4:
            value = rng.normal(0, 1, shape) / np.sqrt(np.prod(shape[1:]))
        elif key.endswith("weight"):
            value = 1.0 + 0.1 * rng.normal(0, 1, shape)
        else:
            value = 0.1 * rng.normal(0, 1, shape)
        out[key] = value.astype(np.float32)
    return out
