"""The paper's policy-value network (Fig. 4) and the evaluator that MCTS calls.

Input: the ``(2N + 1) x M x M`` one-hot masks of :mod:`npmo.policies.observation` (N = 25 slots:
walls, then each object's current and target footprint). A small residual CNN turns them into a
feature vector; the objects' finished flags (N) and the previous action (one-hot of 5N, zeros at
the first step) join "in the middle"; an LSTM cell carries the episode's history; a policy head
gives 5N logits (illegal actions masked to -inf before the softmax) and a value head one number.

Sizes (architecture ``"paper"``): a stride-4 patchify stem to 16 x 16 x 32, two residual blocks,
a stride-2 conv to 8 x 8 x 64, one residual block, a linear layer to 256, LSTM hidden 256. One
batch-1 decision takes about 1-2 ms on one CPU thread (``bench_inference``).

Value: the head's raw output times ``value_scale`` (50, the success bonus) is the value in the
grid world's reward units; losses are taken on the raw (scaled) output.

For search (the MCTS of another module), :class:`NetworkEvaluator` evaluates one state:
``evaluate(world, state, hidden, prev_action) -> (priors (N, 5), value, new_hidden)``.
Checkpoints (:func:`save_checkpoint`, :func:`load_checkpoint`) hold the weights, the
architecture's hyperparameters and a free-form ``meta`` (data, seeds, the command).

The same module, with ``NetConfig.kind = "q"``, is the DQN rows' Q-network: its two heads read as
a dueling Q-head (:mod:`npmo.policies.q_network`). The kind is part of the stored config, and
:func:`load_checkpoint` gives a caller only the kind it asks for: a policy's logits are no
Q-values, nor Q-values a policy.
"""

from __future__ import annotations

import json
import os
import pickle
import statistics
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from npmo.atomic import write_new
from npmo.quoting import shown

from .grid_world import NUM_PRIMITIVES, OBJECT_BASE, WALL, GridState, GridWorld, encode_action
from .observation import MAX_OBJECTS, action_mask_flat, num_channels

CHECKPOINT_FORMAT = "npmo-policy-value-net/1"
POLICY_VALUE = "policy-value"  # NetConfig.kind: policy logits and a value (IL, PPO, distillation)
Q_VALUES = "q"  # NetConfig.kind: the heads read as a dueling Q-head (DQN, q_network.py)
KIND_NAMES = {POLICY_VALUE: "policy-value network (IL, PPO, distillation)", Q_VALUES: "Q-network (DQN)"}


@dataclass(frozen=True)
class NetConfig:
    """Architecture hyperparameters (stored in every checkpoint)."""

    name: str = "paper"
    slots: int = MAX_OBJECTS  # N
    grid_size: int = 64  # M
    stem_channels: int = 32  # after the stride-4 patchify stem (M/4 x M/4)
    stem_stride: int = 4
    stem_blocks: int = 2  # residual blocks at M/4
    mid_channels: int = 64  # after the stride-2 conv (M/8 x M/8)
    mid_blocks: int = 1  # residual blocks at M/8
    squeeze_channels: int = 32  # 1x1 conv before the linear layer (keeps the checkpoint small)
    feature_dim: int = 256  # linear layer after the CNN
    hidden_dim: int = 256  # LSTM cell
    head_dim: int = 256  # policy / value MLP width
    value_scale: float = 50.0  # value = head output * value_scale (reward units)
    kind: str = POLICY_VALUE  # what the heads mean: POLICY_VALUE or Q_VALUES (checkpoints before it: the former)

    @property
    def in_channels(self) -> int:
        return num_channels(self.slots)

    @property
    def num_actions(self) -> int:
        return self.slots * NUM_PRIMITIVES


ARCHITECTURES: dict[str, NetConfig] = {
    "paper": NetConfig(),
}


def make_config(name: str = "paper", **overrides) -> NetConfig:
    try:
        base = ARCHITECTURES[name]
    except KeyError:
        raise ValueError(f"unknown architecture {shown(name)}; choose one of {', '.join(sorted(ARCHITECTURES))}") from None
    return NetConfig(**{**asdict(base), **overrides})


class ResidualBlock(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(x + self.conv2(F.relu(self.conv1(x))))


class PolicyValueNet(nn.Module):
    """Masks + finished flags + previous action + LSTM state -> action logits, value, new state.

    ``forward(masks, finished, prev_action, legal, hidden)`` works on one step of a batch:
    masks ``(B, 2N+1, M, M)`` float, finished ``(B, N)`` float, prev_action ``(B,)`` long with -1
    for "none", legal ``(B, 5N)`` bool or None, hidden a ``(h, c)`` pair of ``(B, H)`` or None.
    It returns masked logits ``(B, 5N)`` (illegal = -inf), value ``(B,)`` in reward units and the
    new ``(h, c)``. :meth:`forward_sequence` runs whole (padded) episodes for training.
    """

    # The stem's look-up table and the weights' (data_ptr, version) it was built from, set by
    # _stem_table when it caches (no gradient wanted); absent until then.
    _table: torch.Tensor
    _table_key: tuple[int, int]

    def __init__(self, config: NetConfig = NetConfig()):
        super().__init__()
        self.config = c = config
        self.stem = nn.Conv2d(c.in_channels, c.stem_channels, c.stem_stride, stride=c.stem_stride)
        self.stem_blocks = nn.Sequential(*[ResidualBlock(c.stem_channels) for _ in range(c.stem_blocks)])
        self.down = nn.Conv2d(c.stem_channels, c.mid_channels, 3, stride=2, padding=1)
        self.mid_blocks = nn.Sequential(*[ResidualBlock(c.mid_channels) for _ in range(c.mid_blocks)])
        self.squeeze = nn.Conv2d(c.mid_channels, c.squeeze_channels, 1)
        side = c.grid_size // c.stem_stride // 2
        self.fc = nn.Linear(c.squeeze_channels * side * side, c.feature_dim)
        self.lstm = nn.LSTMCell(c.feature_dim + c.slots + c.num_actions, c.hidden_dim)
        policy_hidden = nn.Linear(c.hidden_dim, c.head_dim)
        policy_out = nn.Linear(c.head_dim, c.num_actions)
        self.policy_head = nn.Sequential(policy_hidden, nn.ReLU(), policy_out)
        value_hidden = nn.Linear(c.hidden_dim, c.head_dim)
        value_out = nn.Linear(c.head_dim, 1)
        self.value_head = nn.Sequential(value_hidden, nn.ReLU(), value_out)
        # Small last layers: a near-uniform policy and a near-zero value to start from.
        nn.init.orthogonal_(policy_out.weight, 0.01)
        nn.init.zeros_(policy_out.bias)
        nn.init.orthogonal_(value_out.weight, 1.0)
        nn.init.zeros_(value_out.bias)

    # -- pieces ----------------------------------------------------------------------------
    def initial_hidden(self, batch: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(batch, self.config.hidden_dim)
        return z, z.clone()

    def encode(self, masks: torch.Tensor) -> torch.Tensor:
        """CNN features ``(B, feature_dim)`` of mask observations ``(B, 2N+1, M, M)``."""
        return self._trunk(self.stem(masks))

    def encode_grids(self, grid: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """The same features as ``encode(masks_from_grids(grid, targets))``, computed from the
        occupancy and target grids ``(B, M, M)`` directly (see :meth:`stem_from_grids`)."""
        return self._trunk(self.stem_from_grids(grid, targets))

    def _trunk(self, x: torch.Tensor) -> torch.Tensor:
        x = self.stem_blocks(F.relu(x))
        x = self.mid_blocks(F.relu(self.down(x)))
        return F.relu(self.fc(F.relu(self.squeeze(x)).flatten(1)))

    def stem_from_grids(self, grid: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """The stem conv of the one-hot masks, as a table look-up.

        The masks are one-hot per cell (a cell holds one value in the occupancy grid and one in the
        target grid), so the stride-``s`` patchify conv is a sum, over each patch's cells, of the
        conv weight column of the cell's current channel plus that of its target channel: a
        gather of ``M*M`` rows instead of a ``(2N+1)``-channel convolution (same result, exactly
        differentiable, ~10x faster on CPU and 50x less memory per stored frame).
        """
        c = self.config
        s = c.stem_stride
        table = self._stem_table()
        b, m, _ = grid.shape
        pos = self._patch_positions(m, grid.device)  # (M, M) in 0..s*s-1
        idx_cur = grid.long().clamp(0, c.slots + 1) * (s * s) + pos
        idx_tgt = (targets.long().clamp(0, c.slots + 1) + (c.slots + 2)) * (s * s) + pos
        idx = torch.stack([idx_cur, idx_tgt], dim=-1)  # (B, M, M, 2)
        # patch-major: (B, M/s, M/s, s, s, 2) -> one bag of 2 s^2 rows per patch
        idx = idx.reshape(b, m // s, s, m // s, s, 2).permute(0, 1, 3, 2, 4, 5).reshape(-1, 2 * s * s)
        out = F.embedding_bag(idx, table, mode="sum")  # (B * (M/s)^2, C)
        out = out.reshape(b, m // s, m // s, -1).permute(0, 3, 1, 2)
        bias = self.stem.bias
        assert bias is not None, "the stem conv is built with a bias"
        return out + bias.view(1, -1, 1, 1)

    def _stem_table(self) -> torch.Tensor:
        """Rows ``v * s^2 + patch position`` (current values, then target values) of the stem's weights;
        cached while no gradient is wanted and the weights are unchanged."""
        w = self.stem.weight  # (C, 2N+1, s, s)
        key = (w.data_ptr(), w._version)
        if not torch.is_grad_enabled() and getattr(self, "_table_key", None) == key:
            return self._table
        c = self.config
        s = c.stem_stride
        cols = w.permute(1, 2, 3, 0).reshape(c.in_channels, s * s, -1)  # (2N+1, s*s, C)
        zero = cols.new_zeros(1, s * s, cols.shape[-1])
        # value v of the occupancy grid: 0 free, 1 wall (channel 0), i + 2 object i (channel 1 + 2i)
        cur_table = torch.cat([zero, cols[0:1], cols[1::2]], dim=0)  # (N + 2, s*s, C)
        # value v of the target grid: 0 none, i + 2 object i's target (channel 2 + 2i)
        tgt_table = torch.cat([zero, zero, cols[2::2]], dim=0)
        table = torch.cat([cur_table, tgt_table], dim=0).reshape(-1, cols.shape[-1])  # (2(N+2)*s*s, C)
        if not torch.is_grad_enabled():
            self._table, self._table_key = table, key
        return table

    def _patch_positions(self, m: int, device) -> torch.Tensor:
        s = self.config.stem_stride
        r = torch.arange(m, device=device) % s
        return r.view(m, 1) * s + r.view(1, m)

    def middle(self, features: torch.Tensor, finished: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        """The LSTM's input: features, finished flags and the previous action's one-hot (zeros for -1)."""
        onehot = F.one_hot((prev_action + 1).clamp(min=0), self.config.num_actions + 1)[:, 1:].to(features.dtype)
        return torch.cat([features, finished.to(features.dtype), onehot], dim=1)

    def heads(self, h: torch.Tensor, legal: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.policy_head(h)
        if legal is not None:
            logits = logits.masked_fill(~legal, float("-inf"))
        value = self.value_head(h).squeeze(-1) * self.config.value_scale
        return logits, value

    # -- one step, and whole episodes --------------------------------------------------------
    def forward(self, masks, finished, prev_action, legal=None, hidden=None):
        if hidden is None:
            hidden = self.initial_hidden(masks.shape[0])
        x = self.middle(self.encode(masks), finished, prev_action)
        h, c = self.lstm(x, hidden)
        logits, value = self.heads(h, legal)
        return logits, value, (h, c)

    def forward_grids(self, grid, targets, finished, prev_action, legal=None, hidden=None):
        """:meth:`forward` with the occupancy and target grids ``(B, M, M)`` in place of the masks."""
        if hidden is None:
            hidden = self.initial_hidden(grid.shape[0])
        x = self.middle(self.encode_grids(grid, targets), finished, prev_action)
        h, c = self.lstm(x, hidden)
        logits, value = self.heads(h, legal)
        return logits, value, (h, c)

    def forward_sequence(self, grid, targets, finished, prev_action, legal=None, valid=None):
        """Episodes from their first step, in compact form: occupancy and target grids
        ``(T, B, M, M)``, finished ``(T, B, N)``, prev_action ``(T, B)``, legal ``(T, B, 5N)`` ->
        logits ``(T, B, 5N)``, values ``(T, B)``.

        The CNN runs on all ``T * B`` frames at once; the LSTM steps through time. Padding after an
        episode's end is computed and should be masked out of the loss by the caller; given
        ``valid`` ``(T, B)``, the CNN skips the padding (its features zero), which pays where
        episodes of very different lengths share a batch (DQN's demonstrations beside its own).
        """
        t, b = grid.shape[:2]
        flat_grid, flat_targets = grid.reshape(t * b, *grid.shape[2:]), targets.reshape(t * b, *targets.shape[2:])
        if valid is None:
            feats = self.encode_grids(flat_grid, flat_targets)
        else:
            keep = valid.reshape(-1).nonzero().squeeze(1)
            some = self.encode_grids(flat_grid[keep], flat_targets[keep])
            feats = some.new_zeros(t * b, some.shape[1]).index_copy(0, keep, some)
        x = self.middle(feats, finished.reshape(t * b, -1), prev_action.reshape(t * b)).reshape(t, b, -1)
        h, c = self.initial_hidden(b)
        h, c = h.to(x.device), c.to(x.device)
        outs = []
        for k in range(t):
            h, c = self.lstm(x[k], (h, c))
            outs.append(h)
        hs = torch.stack(outs).reshape(t * b, -1)
        logits, value = self.heads(hs, None if legal is None else legal.reshape(t * b, -1))
        return logits.reshape(t, b, -1), value.reshape(t, b)


def masked_log_softmax(logits: torch.Tensor) -> torch.Tensor:
    """Log-probabilities of masked logits; rows with no legal action give zeros, not NaN."""
    out = torch.log_softmax(logits, dim=-1)
    return torch.nan_to_num(out, nan=0.0, neginf=-1e9)


# -- compact states: what training stores per frame --------------------------------------------
def target_grid(world: GridWorld) -> np.ndarray:
    """(M, M) int8: object i's target footprint cells hold i + 2 (target layouts never overlap)."""
    from .observation import footprint_flat_indices

    out = np.zeros(world.m * world.m, dtype=np.int8)
    for i in range(world.n):
        out[footprint_flat_indices(world, i, world.targets[i])] = i + OBJECT_BASE
    return out.reshape(world.m, world.m)


def masks_from_grids(grid: torch.Tensor, targets: torch.Tensor, slots: int = MAX_OBJECTS) -> torch.Tensor:
    """The mask observation (as :class:`~npmo.policies.observation.MaskEncoder`, channel-first) from
    the occupancy grid ``(B, M, M)`` (walls 1, object i as i + 2) and the target grid ``(B, M, M)``.

    So training stores 2 x 4 KB per frame instead of 51 x 4 KB of masks.
    """
    grid = grid.long()
    targets = targets.long()
    b, m, _ = grid.shape
    obj_ids = torch.arange(slots, device=grid.device).view(1, slots, 1, 1) + OBJECT_BASE
    current = grid.unsqueeze(1) == obj_ids  # (B, N, M, M)
    target = targets.unsqueeze(1) == obj_ids
    walls = (grid == WALL).unsqueeze(1)
    pairs = torch.stack([current, target], dim=2).reshape(b, 2 * slots, m, m)
    return torch.cat([walls, pairs], dim=1).float()


def finished_flags(world: GridWorld, state: GridState, slots: int = MAX_OBJECTS) -> np.ndarray:
    out = np.zeros(slots, dtype=np.float32)
    out[: world.n] = world.at_target(state)
    return out


# -- evaluator for search ----------------------------------------------------------------------
class NetworkEvaluator:
    """The network as MCTS sees it: one state in, priors over legal actions, value and hidden out.

    ``hidden`` is the LSTM state after the episode's previous decisions (``initial_hidden()`` at
    the first) and ``prev_action`` the previous ``(object, primitive)`` or None. Inference runs
    under ``torch.no_grad`` on one CPU thread (``threads``).
    """

    def __init__(self, net: PolicyValueNet, threads: int | None = 1):
        if threads is not None:
            torch.set_num_threads(threads)
        self.net = net.eval()
        self.slots = net.config.slots
        self._targets: dict[int, tuple[Any, torch.Tensor]] = {}

    kind = POLICY_VALUE  # the checkpoints it reads

    @classmethod
    def from_checkpoint(cls, path: str | Path, threads: int | None = 1) -> "NetworkEvaluator":
        net, _ = load_checkpoint(path, kind=cls.kind)
        return cls(net, threads)

    def initial_hidden(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net.initial_hidden(1)

    def _target_tensor(self, world: GridWorld) -> torch.Tensor:
        cached = self._targets.get(id(world))
        if cached is None or cached[0]() is not world:
            import weakref

            if len(self._targets) > 64:
                self._targets.clear()
            cached = (weakref.ref(world), torch.from_numpy(target_grid(world)).unsqueeze(0))
            self._targets[id(world)] = cached
        return cached[1]

    @torch.no_grad()
    def forward(self, world: GridWorld, state: GridState, hidden=None, prev_action=None):
        """``(flat legal mask, masked logits (1, 5N), value (1,), new_hidden)`` of one state."""
        if hidden is None:
            hidden = self.initial_hidden()
        legal = action_mask_flat(world, state, self.slots)
        finished = torch.from_numpy(finished_flags(world, state, self.slots)).unsqueeze(0)
        prev = -1 if prev_action is None else encode_action(*prev_action)
        logits, value, new_hidden = self.net.forward_grids(
            torch.from_numpy(state.grid).unsqueeze(0), self._target_tensor(world), finished, torch.tensor([prev]),
            torch.from_numpy(legal).unsqueeze(0), hidden,
        )
        return legal, logits, value, new_hidden

    @torch.no_grad()
    def evaluate(self, world: GridWorld, state: GridState, hidden=None, prev_action=None):
        """``(priors (N, 5) float64 summing to 1 over legal actions, value float, new_hidden)``.

        Where nothing is legal the priors are all zero.
        """
        legal, logits, value, new_hidden = self.forward(world, state, hidden, prev_action)
        priors = np.zeros(self.slots * NUM_PRIMITIVES)
        if legal.any():
            priors = torch.softmax(logits[0].double(), dim=-1).numpy()
            priors[~legal] = 0.0
            priors /= priors.sum()
        return priors.reshape(self.slots, NUM_PRIMITIVES)[: world.n], float(value[0]), new_hidden


# -- checkpoints -------------------------------------------------------------------------------
# A checkpoint is a safetensors file: the tensors (the network's ``net/...``, the training state's
# ``extra/...``) and a JSON header (format, architecture, meta, the training state's structure).
# Reading one parses JSON and copies tensors; nothing in it can run code. Checkpoints of npmo 0.1
# were pickles (torch.save); they are refused with the command that converts them once
# (``npmo train convert``, which reads them weights-only).
CHECKPOINT_SUFFIX = ".safetensors"
_TENSOR, _MAPPING = "__tensor__", "__mapping__"  # the header's markers for a tensor and a mapping's pairs


def _split(value: Any, prefix: str, tensors: dict[str, torch.Tensor]) -> Any:
    """``value`` as JSON with each tensor replaced by ``{"__tensor__": key}`` (the tensor put in
    ``tensors``) and each mapping by its pairs (optimizer states key by integers)."""
    if isinstance(value, torch.Tensor):
        tensors[prefix] = value.detach().cpu().contiguous()
        return {_TENSOR: prefix}
    if isinstance(value, dict):
        return {_MAPPING: [[k, _split(v, f"{prefix}/{i}", tensors)] for i, (k, v) in enumerate(value.items())]}
    if isinstance(value, (list, tuple)):
        return [_split(v, f"{prefix}/{i}", tensors) for i, v in enumerate(value)]
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"a checkpoint holds tensors and plain data, not {type(value).__name__} (at {prefix})")


def _join(value: Any, tensors: dict[str, torch.Tensor]) -> Any:
    """The inverse of :func:`_split`."""
    if isinstance(value, dict):
        if set(value) == {_TENSOR}:
            return tensors[value[_TENSOR]]
        if set(value) == {_MAPPING}:
            return {k: _join(v, tensors) for k, v in value[_MAPPING]}
        raise ValueError(f"unknown entry with keys {sorted(value)[:4]}")
    if isinstance(value, list):
        return [_join(v, tensors) for v in value]
    return value


def save_checkpoint(path: str | Path, net: PolicyValueNet, meta: dict | None = None, *, overwrite: bool = False,
                    extra: dict | None = None) -> None:
    """Write weights, the architecture and ``meta`` (data, seeds, command, ...) to ``path``, a
    ``.safetensors`` file.

    Refuses (FileExistsError) to replace an existing file unless ``overwrite``. ``extra`` holds
    training state (optimizer, step counters) for resuming; it is not needed for inference.
    The file is written to a temporary name first and moved into place.
    """
    from safetensors.torch import save_file

    path = Path(path)
    if path.suffix != CHECKPOINT_SUFFIX:
        raise ValueError(f"{path}: a checkpoint is a {CHECKPOINT_SUFFIX} file")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; refusing to overwrite it")
    tensors = {f"net/{k}": v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    header = {
        "format": CHECKPOINT_FORMAT,
        "config": json.dumps(asdict(net.config)),
        "meta": json.dumps(_split(dict(meta or {}), "meta", tensors)),
        "extra": json.dumps(_split(extra or {}, "extra", tensors)),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    if not overwrite:
        write_new(path, lambda tmp: save_file(tensors, tmp, metadata=header))
        return
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=header)
    os.replace(tmp, path)


def _looks_pickled(path: Path) -> bool:
    """A torch.save file: a zip archive or a bare pickle (protocol 2-5), not a safetensors file
    (an 8-byte header length, then its JSON header's ``{``)."""
    with open(path, "rb") as f:
        head = f.read(9)
    if len(head) == 9 and head[8:9] == b"{":
        return False
    return head[:4] == b"PK\x03\x04" or (head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05"))


def load_checkpoint(path: str | Path, *, with_extra: bool = False, kind: str | None = POLICY_VALUE):
    """``(net, meta)`` from ``path`` (``(net, meta, extra)`` with ``with_extra``); net in eval mode.

    A safetensors file: JSON and tensors, nothing unpickled. A pickle checkpoint of npmo 0.1 is
    refused with the command that converts it; a network of another ``kind`` than asked for
    (``NetConfig.kind``; None: either) and anything else is a one-line ValueError."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if path.is_file() and _looks_pickled(path):  # FileNotFoundError and the like: the commands say those
        raise ValueError(f"{path}: a pickle checkpoint of npmo 0.1, which npmo no longer reads; convert it once with "
                         f"'npmo train convert {path} -o {path.with_suffix(CHECKPOINT_SUFFIX)}'")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            header = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (FileNotFoundError, PermissionError, IsADirectoryError):
        raise
    except (SafetensorError, OSError, ValueError, RuntimeError, MemoryError, OverflowError) as exc:
        raise ValueError(f"{path}: not an npmo policy-value checkpoint (truncated or corrupt: "
                         f"{type(exc).__name__})") from None
    if header.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an npmo policy-value checkpoint")
    try:
        net = PolicyValueNet(NetConfig(**json.loads(header["config"])))
        net.load_state_dict({k[len("net/"):]: v for k, v in tensors.items() if k.startswith("net/")})
        meta = _join(json.loads(header["meta"]), tensors)
        extra = _join(json.loads(header.get("extra", "{}")), tensors)
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError, RecursionError) as exc:
        raise ValueError(f"{path}: a policy-value checkpoint whose contents do not fit its format "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    if kind is not None and net.config.kind != kind:
        raise ValueError(f"{path}: a {KIND_NAMES.get(net.config.kind, shown(net.config.kind))} checkpoint, "
                         f"not a {KIND_NAMES[kind]} one")
    net.eval()
    if with_extra:
        return net, meta, extra
    return net, meta


def _load_pickled(path: str | Path) -> dict:
    """A pickle checkpoint of npmo 0.1, read weights-only (tensors and plain data; a file naming
    any other class or function is refused before anything in it runs): for the conversion only."""
    try:
        payload = torch.load(Path(path), map_location="cpu", weights_only=True)
    except (FileNotFoundError, PermissionError, IsADirectoryError):
        raise
    except pickle.UnpicklingError as exc:
        # torch's message names what it refused ("Unsupported global: GLOBAL io.open ...") on one of
        # its lines; a file that is no pickle at all reads "Unsupported operand ..." instead
        named = next((line.strip() for line in str(exc).splitlines() if "Unsupported global" in line), None)
        if named is None:
            raise ValueError(f"{path}: not an npmo 0.1 checkpoint (unreadable)") from None
        what = named.split("GLOBAL", 1)[-1].split(" was ", 1)[0].strip()
        raise ValueError(f"{path}: refused: the checkpoint names {what[:80]!r}, more than weights and plain data, "
                         "which npmo never unpickles") from None
    except (EOFError, RuntimeError, ValueError, IndexError, KeyError, TypeError, OverflowError, MemoryError,
            OSError) as exc:
        raise ValueError(f"{path}: not an npmo 0.1 checkpoint (truncated or corrupt: {type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an npmo 0.1 policy-value checkpoint")
    return payload


def convert_checkpoint(src: str | Path, dst: str | Path) -> None:
    """A pickle checkpoint of npmo 0.1 (``src``, read weights-only) as a safetensors one (``dst``,
    never overwritten), training state included."""
    payload = _load_pickled(src)
    try:
        net = PolicyValueNet(NetConfig(**payload["config"]))
        net.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ValueError(f"{src}: a checkpoint whose contents do not fit its format ({type(exc).__name__})") from None
    save_checkpoint(dst, net, payload.get("meta", {}), extra=payload.get("extra", {}))


def export_checkpoint(src: str | Path, dst: str | Path, *, overwrite: bool = False) -> None:
    """Copy ``src``'s weights, architecture and meta to ``dst`` without the training state (optimizer)."""
    net, meta = load_checkpoint(src, kind=None)
    save_checkpoint(dst, net, meta, overwrite=overwrite)


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())


# -- timing ------------------------------------------------------------------------------------
def bench_inference(net: PolicyValueNet | None = None, repeats: int = 200, warmup: int = 20, threads: int = 1) -> float:
    """Median milliseconds of one batch-1 decision (the network from the state's grids, softmax) on
    ``threads``; the legality mask and the grid world's step are not included."""
    torch.set_num_threads(threads)
    net = (net or PolicyValueNet()).eval()
    c = net.config
    rng = np.random.default_rng(0)
    grid = torch.from_numpy(rng.integers(0, 4, (1, c.grid_size, c.grid_size)).astype(np.int8))
    targets = torch.from_numpy(rng.integers(0, 4, (1, c.grid_size, c.grid_size)).astype(np.int8))
    finished = torch.zeros(1, c.slots)
    legal = torch.ones(1, c.num_actions, dtype=torch.bool)
    hidden = net.initial_hidden(1)
    times = []
    with torch.no_grad():
        for k in range(warmup + repeats):
            t0 = time.perf_counter()
            logits, value, hidden = net.forward_grids(grid, targets, finished, torch.tensor([k % c.num_actions]), legal, hidden)
            torch.softmax(logits, -1)
            if k >= warmup:
                times.append((time.perf_counter() - t0) * 1000)
    return statistics.median(times)


if __name__ == "__main__":
    net = PolicyValueNet()
    print(f"parameters: {count_parameters(net):,}; batch-1 decision: {bench_inference(net):.2f} ms median (1 thread)")
