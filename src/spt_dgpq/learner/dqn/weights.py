"""The DQN peer's greedy policy as plain arrays: read back without pickle, torch or SB3.

SB3's ``model.zip`` stores the policy with ``torch.save`` (a pickle) and the settings with
cloudpickle, which a record must never make us load. :class:`QNetWeights` keeps what the
greedy policy needs (the Q network's ``Linear`` layers, its ``ReLU``s, the observation map
``(obs - offset) * scale``) in an ``.npz`` of plain arrays (``allow_pickle=False``), and
predicts with NumPy: ``argmax_a Q(x, a)``, SB3's ``predict(deterministic=True)``.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from spt_dgpq._errors import SaveFileError
from spt_dgpq._io import atomic_write_bytes, read_bytes_no_follow

__all__ = ["QNET_FORMAT", "QNetWeights"]

#: Format tag of the ``.npz`` (``format`` member).
QNET_FORMAT = "spt-dgpq/dqn-q-network/1"
_MAX_BYTES = 256 * 1024 * 1024
_MAX_LAYERS = 64


class QNetWeights:
    """A multilayer perceptron ``Linear (ReLU Linear)*`` and the observation map before it.

    Args:
        layers: ``[(W, b), ...]`` with ``W`` of shape ``(out, in)`` and ``b`` ``(out,)``
            (torch's ``Linear`` layout); a ``ReLU`` between consecutive layers.
        obs_scale: Feature scale ``(obs_dim,)``.
        obs_offset: Feature offset ``(obs_dim,)``.
    """

    def __init__(
        self,
        layers: list[tuple[NDArray[np.float32], NDArray[np.float32]]],
        obs_scale: ArrayLike,
        obs_offset: ArrayLike,
    ) -> None:
        self.layers = layers
        self.obs_scale = np.asarray(obs_scale, dtype=np.float64)
        self.obs_offset = np.asarray(obs_offset, dtype=np.float64)

    @classmethod
    def from_model(cls, model: Any, obs_scale: ArrayLike, obs_offset: ArrayLike) -> QNetWeights:
        """The weights of an SB3 ``DQN`` model's online Q network.

        Raises:
            SaveFileError: The network is not ``Linear``/``ReLU`` layers (another
                ``policy_kwargs``), which this format cannot hold.
        """
        import torch

        layers: list[tuple[NDArray[np.float32], NDArray[np.float32]]] = []
        for i, m in enumerate(model.q_net.q_net):
            if isinstance(m, torch.nn.Linear):
                w = m.weight.detach().cpu().numpy().astype(np.float32)
                b = m.bias.detach().cpu().numpy().astype(np.float32)
                layers.append((w, b))
            elif not isinstance(m, torch.nn.ReLU) or i % 2 == 0:
                raise SaveFileError(
                    f"dqn: cannot store a Q network with a {type(m).__name__} layer as arrays"
                )
        return cls(layers, obs_scale, obs_offset)

    def q_values(self, observation: ArrayLike) -> NDArray[np.float32]:
        """``Q(x, .)`` of observations ``(..., obs_dim)``: shape ``(..., n_actions)``."""
        x = (np.asarray(observation, dtype=np.float64) - self.obs_offset) * self.obs_scale
        h = x.astype(np.float32)
        for j, (w, b) in enumerate(self.layers):
            h = h @ w.T + b
            if j + 1 < len(self.layers):
                h = np.maximum(h, 0.0)
        return h

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[Any, Any]:
        """Greedy action(s) (SB3-style; ``deterministic`` is ignored: always greedy)."""
        obs = np.asarray(observation, dtype=np.float64)
        q = self.q_values(obs)
        a = np.argmax(q, axis=-1)
        return (int(a) if obs.ndim == 1 else a), state

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the ``.npz`` atomically."""
        arrays: dict[str, Any] = {
            "format": np.array(QNET_FORMAT),
            "obs_scale": self.obs_scale,
            "obs_offset": self.obs_offset,
        }
        for j, (w, b) in enumerate(self.layers):
            arrays[f"w{j}"], arrays[f"b{j}"] = w, b
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> QNetWeights:
        """Read a file :meth:`save` wrote (never a pickle; every shape checked).

        Raises:
            SaveFileError: Not such a file, or inconsistent shapes (one line).
        """
        p = Path(path)
        try:
            data = read_bytes_no_follow(p, _MAX_BYTES)
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                arrays = {k: np.asarray(z[k]) for k in z.files}
        except (OSError, ValueError, KeyError) as exc:
            raise SaveFileError(f"{p}: not a DQN weights file ({exc})") from None
        if str(arrays.get("format", "")) != QNET_FORMAT:
            raise SaveFileError(f"{p}: not a DQN weights file (format {QNET_FORMAT} expected)")
        scale, offset = _vector(arrays, "obs_scale", p), _vector(arrays, "obs_offset", p)
        return cls(_layers(arrays, p), scale, offset)


def _vector(arrays: dict[str, Any], key: str, p: Path) -> NDArray[np.float64]:
    v = arrays.get(key)
    if v is None or v.ndim != 1 or v.dtype.kind != "f" or not np.all(np.isfinite(v)):
        raise SaveFileError(f"{p}: {key}: must be a finite float vector")
    return np.asarray(v, dtype=np.float64)


def _layers(
    arrays: dict[str, Any], p: Path
) -> list[tuple[NDArray[np.float32], NDArray[np.float32]]]:
    layers = []
    width = _vector(arrays, "obs_scale", p).shape[0]
    for j in range(_MAX_LAYERS + 1):
        if f"w{j}" not in arrays:
            break
        w, b = arrays[f"w{j}"], arrays.get(f"b{j}")
        if (
            w.ndim != 2
            or b is None
            or b.shape != (w.shape[0],)
            or w.shape[1] != width
            or w.dtype != np.float32
            or b.dtype != np.float32
            or not (np.all(np.isfinite(w)) and np.all(np.isfinite(b)))
        ):
            raise SaveFileError(f"{p}: layer {j}: inconsistent or non-finite weights")
        layers.append((w, b))
        width = w.shape[0]
    if not layers or len(layers) > _MAX_LAYERS:
        raise SaveFileError(f"{p}: no layers (or more than {_MAX_LAYERS})")
    return layers
