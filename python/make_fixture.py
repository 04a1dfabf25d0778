"""Writes penn/tests/fixtures/python_made.safetensors: a tiny PENN made by Python's own
`safetensors` package (0.8.0, NumPy 2.4.6 when the committed file was made), which the Rust
reader must load exactly (penn/tests/interop_fixture.rs). Every weight is
float32(((j * 7919) % 1000 - 500) / 1000) for j counting over the tensors in the order below;
the metadata also carries this script's NumPy reference predictions for three windows.

    pip install numpy safetensors
    python python/make_fixture.py
"""

import json
import os
import sys

import numpy as np
from safetensors.numpy import save_file

sys.path.insert(0, os.path.dirname(__file__))
import penn_reference  # noqa: E402

B, N, M, H, HIDDEN = 2, 3, 2, 1, 4
config = {
    "members": B,
    "hidden": [HIDDEN],
    "state_dim": N,
    "action_dim": M,
    "history": H,
    "dt": 0.1,
    "map_encoder": None,
    "init_max_logvar": 0.5,
    "init_min_logvar": -10.0,
    "fallback_scales": {"state": [10.0, 1.0, 0.5], "action": [4.0, 10.0], "state_rate": [3.0, 3.0, 1.0]},
    "state_scale": [10.0, 5.0, 1.0],
}
normalizer = {
    "pair_mean": [8.0, -0.03, -0.05, -0.4, 10.7],
    "pair_std": [3.7, 0.48, 0.39, 4.3, 5.0],
    "target_mean": [0.14, -0.04, -0.018],
    "target_std": [8.7, 4.3, 1.15],
    "fitted": True,
}
shapes = [
    ("layers.0.weight", (B, H * (N + M), HIDDEN)),
    ("layers.0.bias", (B, HIDDEN)),
    ("layers.1.weight", (B, HIDDEN, 2 * N)),
    ("layers.1.bias", (B, 2 * N)),
    ("max_logvar", (N,)),
    ("min_logvar", (N,)),
]
tensors, j = {}, 0
for name, shape in shapes:
    size = int(np.prod(shape))
    values = [((k * 7919) % 1000 - 500) / 1000.0 for k in range(j, j + size)]
    tensors[name] = np.array(values, dtype=np.float32).reshape(shape)
    j += size
# Bounds the network can use: max above min.
tensors["max_logvar"] = tensors["max_logvar"] + np.float32(1.0)
tensors["min_logvar"] = tensors["min_logvar"] - np.float32(5.0)

windows = np.array([[8.0, 0.1, -0.05, 0.3, 9.0], [12.0, -0.5, 0.4, -2.0, 14.0], [3.0, 0.0, 0.0, 1.0, 4.0]])
model = ({k: v.astype(np.float64) for k, v in tensors.items()}, config, {k: np.asarray(v) for k, v in normalizer.items() if k != "fitted"})
mean, logvar = penn_reference.predict(model, windows)
metadata = {
    "format": "penn-safetensors",
    "version": "1",
    "config": json.dumps(config),
    "normalizer": json.dumps(normalizer),
    "reference_windows": json.dumps(windows.tolist()),
    "reference_mean": json.dumps(mean.tolist()),
    "reference_log_variance": json.dumps(logvar.tolist()),
}
out = os.path.join(os.path.dirname(__file__), "..", "penn", "tests", "fixtures", "python_made.safetensors")
os.makedirs(os.path.dirname(out), exist_ok=True)
save_file(tensors, out, metadata=metadata)
print("wrote", os.path.normpath(out))
