"""Makes the LeRobot parity fixtures of tests/test_lerobot_policies.py with LeRobot itself.

Run once, in an environment of its own (Python >= 3.12), from the repository root:

    python3.12 -m venv /tmp/lerobot && /tmp/lerobot/bin/pip install lerobot==0.6.1
    /tmp/lerobot/bin/python tests/data/lerobot/make_fixtures.py

Last run with lerobot 0.6.1, torch 2.11.0, torchvision 0.26.0, safetensors 0.8.0 (recorded in
each fixture's `versions.json`). For each policy it builds a small LeRobot model with random
weights (every parameter and buffer drawn, BatchNorm statistics and LayerNorm affines
included), saves it with LeRobot's own `save_pretrained` (the policy and its pre- and
post-processors), runs LeRobot's processors and policy on recorded inputs, and writes:

    <policy>/pretrained_model/   what save_pretrained wrote, less the vision backbone's
                                 weights (44 MB for ResNet-18), which `backbone_weights`
                                 draws again from its seed (tests/lerobot_fixtures.py)
    <policy>/backbone_shapes.json  the left-out weights' keys and shapes
    <policy>/io.safetensors      inputs and LeRobot's outputs
    <policy>/versions.json

ACT: observation.state [4] and one camera (observation.images.top, 3 x 64 x 96), actions [3],
d_model 32, 2 heads, FF 64, 1 + 1 layers, VAE 1 layer, latent 4, chunk 5. Outputs: the actions
with z = 0 (eval mode) normalised and in env units, and the VAE posterior's mu and log-variance
for recorded action chunks (train mode, dropout 0).
"""

from __future__ import annotations

import json
import shutil
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # tests/, for what the tests share
from lerobot_fixtures import BACKBONE_PREFIX, backbone_weights  # noqa: E402

HERE = Path(__file__).resolve().parent


def _versions() -> dict:
    return {p: metadata.version(p) for p in ("lerobot", "torch", "torchvision", "safetensors")}


def _randomise(module: torch.nn.Module, seed: int) -> None:
    """Every parameter and BatchNorm statistic drawn: weights N(0, 0.2), norms' scales around 1,
    running variances positive; the backbone's from `backbone_weights` (the tests redraw them).
    Other buffers (ACT's fixed sine table of the VAE encoder) stay as the model made them."""
    g = torch.Generator().manual_seed(seed)
    state = module.state_dict()
    drawn = {k for k, _ in module.named_parameters()} | {k for k in state if k.endswith(("running_mean", "running_var"))}
    backbone = backbone_weights({k: tuple(v.shape) for k, v in state.items() if k.startswith(BACKBONE_PREFIX)})
    new = {}
    for key, value in state.items():
        if key in backbone:
            new[key] = torch.from_numpy(backbone[key])
        elif key not in drawn or not value.is_floating_point():
            new[key] = value
        elif key.endswith("running_var"):
            new[key] = 0.5 + torch.rand(value.shape, generator=g)
        elif "norm" in key and key.endswith("weight"):
            new[key] = 1.0 + 0.1 * torch.randn(value.shape, generator=g)
        else:
            new[key] = 0.2 * torch.randn(value.shape, generator=g)
    module.load_state_dict(new)


def act() -> None:
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    out = HERE / "act"
    shutil.rmtree(out, ignore_errors=True)
    pretrained = out / "pretrained_model"
    features = {"observation.state": PolicyFeature(FeatureType.STATE, (4,)),
                "observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 64, 96))}
    config = ACTConfig(device="cpu", pretrained_backbone_weights=None, input_features=features,
                       output_features={"action": PolicyFeature(FeatureType.ACTION, (3,))},
                       chunk_size=5, n_action_steps=5, dim_model=32, n_heads=2, dim_feedforward=64,
                       n_encoder_layers=1, n_decoder_layers=1, n_vae_encoder_layers=1, latent_dim=4, dropout=0.0)
    torch.manual_seed(0)
    policy = ACTPolicy(config)
    _randomise(policy, 1)
    rng = np.random.default_rng(2)
    stats = {"observation.state": {"mean": rng.normal(0, 1, 4), "std": rng.uniform(0.5, 2, 4)},
             "action": {"mean": rng.normal(0, 1, 3), "std": rng.uniform(0.5, 2, 3)},
             "observation.images.top": {"mean": np.array([0.485, 0.456, 0.406]).reshape(3, 1, 1),
                                        "std": np.array([0.229, 0.224, 0.225]).reshape(3, 1, 1)}}
    stats = {k: {s: torch.tensor(v, dtype=torch.float32) for s, v in d.items()} for k, d in stats.items()}
    pre, post = make_pre_post_processors(config, dataset_stats=stats)
    policy.save_pretrained(pretrained)
    pre.save_pretrained(pretrained)
    post.save_pretrained(pretrained)

    state = rng.normal(0, 1, (2, 4)).astype(np.float32)
    image = rng.integers(0, 256, (2, 64, 96, 3), dtype=np.uint8)  # HWC, as our envs render
    chunk = rng.normal(0, 1, (2, 5, 3)).astype(np.float32)  # actions for the posterior, env units
    is_pad = np.array([[False] * 5, [False, False, False, True, True]])
    batch = {"observation.state": torch.from_numpy(state),
             "observation.images.top": torch.from_numpy(image).permute(0, 3, 1, 2).float() / 255.0}
    policy.eval()
    with torch.no_grad():
        actions_norm = policy.predict_action_chunk(pre(dict(batch)))  # z = 0
        actions = post(actions_norm)
        policy.train()  # the VAE encoder runs in train mode; dropout is 0
        train_batch = pre({**batch, "action": torch.from_numpy(chunk), "action_is_pad": torch.from_numpy(is_pad)})
        train_batch["observation.images"] = [train_batch[k] for k in config.image_features]  # as ACTPolicy.forward
        _, (mu, logvar) = policy.model(train_batch)
    save_file({"state": torch.from_numpy(state), "image": torch.from_numpy(image), "chunk": torch.from_numpy(chunk),
               "chunk_is_pad": torch.from_numpy(is_pad), "actions_normalized": actions_norm.contiguous(),
               "actions": actions.contiguous(), "mu": mu.contiguous(), "logvar": logvar.contiguous()},
              str(out / "io.safetensors"))
    weights = load_file(str(pretrained / "model.safetensors"))
    kept = {k: v for k, v in weights.items() if not k.startswith(BACKBONE_PREFIX)}
    save_file(kept, str(pretrained / "model.safetensors"))
    shapes = {k: list(v.shape) for k, v in weights.items() if k not in kept}
    (out / "backbone_shapes.json").write_text(json.dumps(shapes, indent=0, sort_keys=True) + "\n")
    (out / "versions.json").write_text(json.dumps(_versions(), indent=1) + "\n")
    print(f"act: {len(weights)} tensors, {len(weights) - len(kept)} backbone ones left to backbone_weights -> {out}")


if __name__ == "__main__":
    act()
