"""LeRobot policies in our Flax modules: a LeRobot `pretrained_model/` folder (`config.json`,
`model.safetensors` and the normalisation statistics, in either layout LeRobot has written) ->
our policy config, parameter tree and Normalizer, computing what LeRobot computes.

    config, params, normalizer = lerobot.read_act(folder)
    policy = policies.make(config, normalizer, action_size)

Observation names map as our LeRobot dataset import names them (`aloha_jax.data.lerobot`):
`observation.state` -> `agent_pos`, `observation.images.<camera>` -> `pixels.<camera>`,
`observation.image` -> `pixels`. Options of LeRobot's that our model does not have are refused
with one line naming the option, never approximated.

Statistics: LeRobot >= 0.4 keeps them in `policy_preprocessor_step_*_normalizer_processor.safetensors`
(and the unnormaliser's file), <= 0.3 as `normalize_inputs.buffer_<feature>.<stat>` buffers in
`model.safetensors`; LeRobot normalises by (x - mean) / (std + 1e-8) (MEAN_STD) or to [-1, 1] by
min and max (MIN_MAX), images after scaling them to [0, 1].
"""

from __future__ import annotations

import json
import os

import numpy as np

EPS = 1e-8  # LeRobot's normaliser epsilon

ACT_FIELDS = {  # LeRobot ACTConfig field -> ours
    "chunk_size": "horizon", "n_action_steps": "action_horizon", "dim_model": "d_model", "n_heads": "heads",
    "dim_feedforward": "ff_dim", "n_encoder_layers": "enc_layers", "n_decoder_layers": "dec_layers",
    "n_vae_encoder_layers": "cvae_layers", "latent_dim": "latent_dim", "kl_weight": "kl_weight",
}
# LeRobot ACTConfig fields that must have these values: our ACT has no other.
ACT_REQUIRED = {"n_obs_steps": 1, "vision_backbone": "resnet18", "replace_final_stride_with_dilation": False,
                "pre_norm": False, "feedforward_activation": "relu", "use_vae": True}


def our_key(feature: str) -> str:
    """A LeRobot feature name -> our observation key."""
    if feature == "observation.state":
        return "agent_pos"
    if feature == "observation.image":
        return "pixels"
    if feature.startswith("observation.images."):
        return "pixels." + feature[len("observation.images."):]
    raise ValueError(f"LeRobot feature {feature!r} has no observation key of ours (valid: observation.state, "
                     "observation.image, observation.images.<camera>)")


def read_folder(folder: str) -> tuple[dict, dict[str, np.ndarray], dict[str, dict[str, np.ndarray]]]:
    """-> (config.json, {weight key: array}, {feature: {stat: array}}); missing files raise a
    one-line ValueError naming them."""
    from safetensors.numpy import load_file

    paths = {name: os.path.join(folder, name) for name in ("config.json", "model.safetensors")}
    for name, path in paths.items():
        if not os.path.isfile(path):
            raise ValueError(f"{folder}: no {name} (a LeRobot pretrained_model folder holds config.json and "
                             "model.safetensors)")
    with open(paths["config.json"]) as f:
        config = json.load(f)
    weights = load_file(paths["model.safetensors"])
    return config, weights, _statistics(folder, weights)


def _statistics(folder: str, weights: dict) -> dict[str, dict[str, np.ndarray]]:
    """The normalisation statistics: the processor files' (newer layout), else the model's
    `normalize_*.buffer_*` buffers (older layout)."""
    from safetensors.numpy import load_file

    stats: dict[str, dict[str, np.ndarray]] = {}
    for pipeline in ("policy_preprocessor.json", "policy_postprocessor.json"):
        path = os.path.join(folder, pipeline)
        if not os.path.isfile(path):
            continue
        with open(path) as f:
            steps = json.load(f).get("steps", [])
        for step in steps:
            if "normalizer" in step.get("registry_name", "") and step.get("state_file"):
                for key, value in load_file(os.path.join(folder, step["state_file"])).items():
                    feature, stat = key.rsplit(".", 1)
                    stats.setdefault(feature, {})[stat] = value
    if stats:
        return stats
    for key, value in weights.items():
        if ".buffer_" in key and key.startswith(("normalize_inputs.", "normalize_targets.", "unnormalize_outputs.")):
            buffer, stat = key.split(".buffer_", 1)[1].rsplit(".", 1)
            stats.setdefault(_feature_of_buffer(buffer), {})[stat] = value
    if not stats:
        raise ValueError(f"{folder}: no normalisation statistics (neither policy_preprocessor.json's files nor "
                         "normalize_* buffers in model.safetensors)")
    return stats


def _feature_of_buffer(name: str) -> str:
    """'observation_images_top' -> 'observation.images.top' (the older buffers' names)."""
    for prefix in ("observation_images_", "observation_"):
        if name.startswith(prefix):
            return prefix.replace("_", ".") + name[len(prefix):]
    return name


def normalizer(stats: dict, features: dict, mapping: dict):
    """LeRobot's statistics of `features` ({name: {"type", "shape"}}) under `mapping` ({feature
    type: mode}) -> our Normalizer computing the same normalisation (images: uint8 HWC)."""
    from aloha_jax.data.normalize import Normalizer

    out = {}
    for name, feature in features.items():
        mode = mapping.get(feature["type"], "IDENTITY")
        s = {k: np.asarray(v, np.float64).reshape(-1) for k, v in stats.get(name, {}).items()}
        visual = feature["type"] == "VISUAL"
        if mode == "MEAN_STD":
            scale, offset = 1.0 / (s["std"] + EPS), -s["mean"] / (s["std"] + EPS)
        elif mode == "MIN_MAX":
            span = np.where(s["max"] - s["min"] == 0, EPS, s["max"] - s["min"])
            scale, offset = 2.0 / span, -1.0 - 2.0 * s["min"] / span
        elif mode == "IDENTITY":
            size = feature["shape"][0]
            scale, offset = np.ones(size), np.zeros(size)
        else:
            raise ValueError(f"LeRobot normalization mode {mode!r} of {name!r} is not supported; valid: "
                             "MEAN_STD, MIN_MAX, IDENTITY")
        if visual:
            scale = scale / 255.0  # LeRobot's images are in [0, 1], ours uint8
        key = "action" if name == "action" else f"obs/{our_key(name)}"
        out[key] = {"scale": scale.astype(np.float32), "offset": offset.astype(np.float32)}
    return Normalizer(out)


def act_config(lr: dict):
    """LeRobot ACT config.json -> our ACT policy config (the released layers: frozen BatchNorm,
    DETR's normalised sine positions, torch's LayerNorm epsilon)."""
    from aloha_jax import policies

    if lr.get("type") != "act":
        raise ValueError(f"config.json type {lr.get('type')!r}: not an ACT policy")
    for key, value in ACT_REQUIRED.items():
        if lr.get(key, value) != value:
            raise ValueError(f"LeRobot ACT option {key}={lr[key]!r} is not supported (our ACT: {value!r})")
    inputs = lr["input_features"]
    unsupported = sorted(k for k in inputs if k != "observation.state" and inputs[k]["type"] != "VISUAL")
    if unsupported or "observation.state" not in inputs:
        raise ValueError(f"LeRobot ACT inputs {sorted(inputs)}: our ACT takes observation.state and cameras "
                         f"only (not {unsupported or 'images without observation.state'})")
    c = policies.default_config("act")
    for theirs, ours in ACT_FIELDS.items():
        c[ours] = lr[theirs]
    c.dropout = c.attention_dropout = lr["dropout"]
    c.backbone_norm, c.position_2d, c.layer_norm_eps = "frozen_batch", "sine_normalized", 1e-5
    return c


def act_params(weights: dict[str, np.ndarray], config) -> dict:
    """LeRobot ACT `model.safetensors` -> our ACT parameter tree {"params": ...}; every key is
    used (a leftover raises), and the VAE encoder's fixed sine table is checked, not copied."""
    from aloha_jax.policies.nets import transformer as tf

    w = {k.removeprefix("model."): np.asarray(v, np.float32) for k, v in weights.items()}
    used = set()

    def take(key):
        if key not in w:
            raise ValueError(f"LeRobot ACT weights lack {key!r}: model.safetensors is not a whole ACT of this config")
        used.add(key)
        return w[key]

    def dense(prefix):
        return {"kernel": take(f"{prefix}.weight").T, "bias": take(f"{prefix}.bias")}

    d, heads = config.d_model, config.heads
    p = {"cls": take("vae_encoder_cls_embed.weight"), "extra_pos": take("encoder_1d_feature_pos_embed.weight"),
         "queries": take("decoder_pos_embed.weight"), "head": dense("action_head"),
         "latent_in": dense("encoder_latent_input_proj"), "state_in": dense("encoder_robot_state_input_proj"),
         "cvae_state": dense("vae_encoder_robot_state_input_proj"),
         "cvae_action": dense("vae_encoder_action_input_proj"), "latent_head": dense("vae_encoder_latent_output_proj"),
         "feat_proj": {"kernel": _conv(take("encoder_img_feat_input_proj.weight")),
                       "bias": take("encoder_img_feat_input_proj.bias")},
         "backbone": _resnet(take),
         "encoder": {f"EncoderLayer_{i}": _encoder_layer(take, f"encoder.layers.{i}", dense, heads)
                     for i in range(config.enc_layers)},
         "cvae_encoder": {f"EncoderLayer_{i}": _encoder_layer(take, f"vae_encoder.layers.{i}", dense, heads)
                          for i in range(config.cvae_layers)},
         "decoder": {**{f"DecoderLayer_{i}": _decoder_layer(take, f"decoder.layers.{i}", dense, heads)
                        for i in range(config.dec_layers)}, "LayerNorm_0": _layer_norm(take, "decoder.norm")}}
    if "vae_encoder_pos_enc" in w:
        table = take("vae_encoder_pos_enc")[0]
        if np.abs(table - tf.sinusoidal(table.shape[0], d)).max() > 1e-5:
            raise ValueError("LeRobot ACT's vae_encoder_pos_enc is not the sine table our ACT computes")
    left = sorted(set(w) - used)
    if left:
        raise ValueError(f"LeRobot ACT weights our ACT has no place for: {left[:5]}{' ...' if len(left) > 5 else ''}")
    return {"params": p}


def _conv(weight):
    """torch Conv2d [O, I, kh, kw] -> flax [kh, kw, I, O]."""
    return weight.transpose(2, 3, 1, 0)


def _layer_norm(take, prefix):
    return {"scale": take(f"{prefix}.weight"), "bias": take(f"{prefix}.bias")}


def _attention(take, prefix, heads):
    """torch MultiheadAttention (in_proj q, k, v stacked) -> flax MultiHeadDotProductAttention."""
    weight, bias = take(f"{prefix}.in_proj_weight"), take(f"{prefix}.in_proj_bias")
    d = weight.shape[1]
    out = {}
    for i, name in enumerate(("query", "key", "value")):
        out[name] = {"kernel": weight[i * d:(i + 1) * d].T.reshape(d, heads, d // heads),
                     "bias": bias[i * d:(i + 1) * d].reshape(heads, d // heads)}
    out["out"] = {"kernel": take(f"{prefix}.out_proj.weight").T.reshape(heads, d // heads, d),
                  "bias": take(f"{prefix}.out_proj.bias")}
    return out


def _encoder_layer(take, prefix, dense, heads):
    return {"MultiHeadDotProductAttention_0": _attention(take, f"{prefix}.self_attn", heads),
            "LayerNorm_0": _layer_norm(take, f"{prefix}.norm1"), "LayerNorm_1": _layer_norm(take, f"{prefix}.norm2"),
            "_FF_0": {"Dense_0": dense(f"{prefix}.linear1"), "Dense_1": dense(f"{prefix}.linear2")}}


def _decoder_layer(take, prefix, dense, heads):
    return {"MultiHeadDotProductAttention_0": _attention(take, f"{prefix}.self_attn", heads),
            "MultiHeadDotProductAttention_1": _attention(take, f"{prefix}.multihead_attn", heads),
            "LayerNorm_0": _layer_norm(take, f"{prefix}.norm1"), "LayerNorm_1": _layer_norm(take, f"{prefix}.norm2"),
            "LayerNorm_2": _layer_norm(take, f"{prefix}.norm3"),
            "_FF_0": {"Dense_0": dense(f"{prefix}.linear1"), "Dense_1": dense(f"{prefix}.linear2")}}


def _frozen_bn(take, prefix):
    return {"scale": take(f"{prefix}.weight"), "bias": take(f"{prefix}.bias"),
            "running_mean": take(f"{prefix}.running_mean"), "running_var": take(f"{prefix}.running_var")}


def _resnet(take):
    """torchvision ResNet-18 (FrozenBatchNorm2d) keys under backbone. -> our ResNet18(norm="frozen_batch")."""
    out = {"Conv_0": {"kernel": _conv(take("backbone.conv1.weight"))}, "FrozenBatchNorm_0": _frozen_bn(take, "backbone.bn1")}
    for stage in range(4):
        for j in range(2):
            prefix, block = f"backbone.layer{stage + 1}.{j}", {}
            block["Conv_0"] = {"kernel": _conv(take(f"{prefix}.conv1.weight"))}
            block["FrozenBatchNorm_0"] = _frozen_bn(take, f"{prefix}.bn1")
            block["Conv_1"] = {"kernel": _conv(take(f"{prefix}.conv2.weight"))}
            block["FrozenBatchNorm_1"] = _frozen_bn(take, f"{prefix}.bn2")
            if stage > 0 and j == 0:
                block["Conv_2"] = {"kernel": _conv(take(f"{prefix}.downsample.0.weight"))}
                block["FrozenBatchNorm_2"] = _frozen_bn(take, f"{prefix}.downsample.1")
            out[f"BasicBlock_{2 * stage + j}"] = block
    return out


def check_env(env, lr: dict, what: str) -> None:
    """An env's observation and action sizes against a LeRobot policy's features (`lr`: its
    config.json); a mismatch raises a one-line ValueError starting with `what`."""
    obs = env.observation_size  # {"agent_pos": 14, "pixels": {camera: (H, W, 3)}}
    obs = obs if isinstance(obs, dict) else {}
    sizes = {"agent_pos": obs.get("agent_pos"), **{f"pixels.{cam}": s for cam, s in obs.get("pixels", {}).items()}}
    for name, feature in lr["input_features"].items():
        shape = list(feature["shape"])
        want = shape[0] if feature["type"] != "VISUAL" else (shape[1], shape[2], shape[0])
        if sizes.get(our_key(name)) != want:
            raise ValueError(f"{what}: observation {our_key(name)} is {sizes.get(our_key(name))}, the policy's {name} is {want}")
    action = lr["output_features"]["action"]["shape"][0]
    if env.action_size != action:
        raise ValueError(f"{what}: {env.action_size} actions, the policy has {action}")


def read_act(folder: str):
    """A LeRobot ACT `pretrained_model/` folder -> (our ACT config, parameters, Normalizer)."""
    lr, weights, stats = read_folder(folder)
    config = act_config(lr)
    features = {**lr["input_features"], **lr["output_features"]}
    norm = normalizer(stats, features, lr.get("normalization_mapping", {}))
    return config, act_params(weights, config), norm
