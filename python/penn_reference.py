"""A reference of the PENN forward pass in NumPy, for models written by `experiments export`.

    python python/penn_reference.py MODEL.safetensors [--check MODEL.check.safetensors]

Loads the exported model (weights as tensors, config and normalizer in the metadata) and, with
--check, runs the windows of the check file through it and prints the largest differences from
the predictions our Rust inference wrote beside them. Needs `pip install numpy safetensors`;
torch is optional (`to_torch` below). The math follows `penn::InferenceEngine`: standardize the
window, the members' layers (ReLU after each but the last), split mean and raw log-variance,
bound it (PETS), and map both back to physical units.
"""

import argparse
import json

import numpy as np
from safetensors import safe_open


def load(path):
    """The model's tensors (float64) and its metadata (config, normalizer parsed)."""
    with safe_open(path, framework="np") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k).astype(np.float64) for k in f.keys()}
    if meta.get("format") != "penn-safetensors":
        raise ValueError(f"{path}: not a penn-safetensors file")
    config, norm = json.loads(meta["config"]), json.loads(meta["normalizer"])
    if config.get("first_layer", "Dense") != "Dense":
        raise ValueError(f"{path}: this reference computes dense first layers only")
    return tensors, config, {k: np.asarray(v) for k, v in norm.items() if k != "fitted"}


def softplus(z):
    return np.logaddexp(0.0, z)


def conv(x, w, b):
    """Stride-2 3x3 convolution without padding: x [K, C, S, S], w [O, C, 3, 3] -> [K, O, s, s]."""
    s = (x.shape[-1] - 3) // 2 + 1
    taps = np.stack([x[:, :, i:i + 2 * s - 1:2, j:j + 2 * s - 1:2] for i in range(3) for j in range(3)], -1)
    return np.einsum("kcxyt,oct->koxy", taps, w.reshape(w.shape[0], w.shape[1], 9)) + b[None, :, None, None]


def predict(model, windows, patches=None):
    """Per-member mean of xdot and its log-variance, physical units, each [K, B, n]."""
    t, cfg, norm = model
    n, p, layers = cfg["state_dim"], cfg["state_dim"] + cfg["action_dim"], len(cfg["hidden"]) + 1
    z = ((windows.reshape(len(windows), -1, p) - norm["pair_mean"]) / norm["pair_std"]).reshape(len(windows), -1)
    h = np.einsum("kf,bfo->bko", z, t["layers.0.weight"]) + t["layers.0.bias"][:, None, :]
    if cfg["map_encoder"] is not None:  # each member's encoder on the patch, into layer 0
        side = int(round(np.sqrt(patches.shape[1])))
        x = patches.reshape(-1, 1, side, side).astype(np.float64)
        for b in range(cfg["members"]):
            e = lambda name: t[f"encoder.{b}.{name}"]
            feats = np.maximum(conv(np.maximum(conv(x, e("conv1_weight"), e("conv1_bias")), 0), e("conv2_weight"), e("conv2_bias")), 0)
            h[b] += feats.reshape(len(x), -1) @ t["encoder.map_weight"][b]
    for l in range(1, layers):
        h = np.einsum("bkf,bfo->bko", np.maximum(h, 0), t[f"layers.{l}.weight"]) + t[f"layers.{l}.bias"][:, None, :]
    mean, raw = h[..., :n], h[..., n:]
    hi, lo = t["max_logvar"], t["min_logvar"]
    logvar = lo + softplus(hi - softplus(hi - raw) - lo)
    sd = norm["target_std"]
    mean = norm["target_mean"] + sd * mean
    return mean.transpose(1, 0, 2), (logvar + 2 * np.log(sd)).transpose(1, 0, 2)


def to_torch(path):
    """The tensors as torch tensors (float32), for a user's own module; needs torch."""
    from safetensors.torch import load_file

    return load_file(path)


def main():
    a = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    a.add_argument("model")
    a.add_argument("--check", help="a check file written by `experiments export --check K`")
    args = a.parse_args()
    model = load(args.model)
    print(f"{args.model}: {model[1]['members']} members, hidden {model[1]['hidden']}, H = {model[1]['history']}")
    if args.check:
        with safe_open(args.check, framework="np") as f:
            c = {k: f.get_tensor(k) for k in f.keys()}
        mean, logvar = predict(model, c["windows"].astype(np.float64), c.get("patches"))
        # The mean relative to each component's spread (target_std: an output near 0 has no
        # relative error of its own); the log-variance's difference is the variance's relative one.
        d_mean = np.abs(mean - c["mean"])
        d_var = np.abs(logvar - c["log_variance"])
        sd = model[2]["target_std"]
        print(f"{len(mean)} windows x {mean.shape[1]} members x {mean.shape[2]} components")
        print(f"mean of xdot: max |difference| {d_mean.max():.3e}, relative to target_std {(d_mean / sd).max():.3e}")
        print(f"variance of xdot: max relative difference {np.expm1(d_var).max():.3e}")
        worst = max((d_mean / sd).max(), np.expm1(d_var).max())
        print("max relative difference", f"{worst:.3e}", "(<= 1e-5: agrees)" if worst <= 1e-5 else "(> 1e-5: DISAGREES)")


if __name__ == "__main__":
    main()
