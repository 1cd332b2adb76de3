"""The policy-value network: shapes, masking, the evaluator, the fast stem, checkpoints."""

import numpy as np
import pytest
import torch

from npmo.policies.generator import generate_problems
from npmo.policies.grid_world import GridWorld
from npmo.policies.observation import MaskEncoder, action_mask_flat
from npmo.policies.network import (
    ARCHITECTURES, NetworkEvaluator, PolicyValueNet, load_checkpoint, make_config, masks_from_grids,
    save_checkpoint, target_grid,
)

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def world():
    return GridWorld(generate_problems(6, 1, 10_000)[0])


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return PolicyValueNet().eval()


def test_forward_shapes_and_masking(net):
    b = 3
    masks = torch.rand(b, 51, 64, 64).round()
    legal = torch.zeros(b, 125, dtype=torch.bool)
    legal[:, [0, 7, 33]] = True
    logits, value, (h, c) = net(masks, torch.zeros(b, 25), torch.tensor([-1, 4, 124]), legal)
    assert logits.shape == (b, 125) and value.shape == (b,) and h.shape == c.shape == (b, 256)
    probs = torch.softmax(logits, -1)
    assert torch.all(probs[~legal] == 0)
    assert torch.allclose(probs.sum(-1), torch.ones(b))


def test_masks_from_grids_match_the_encoder_and_the_fast_stem_matches_the_conv(world, net):
    state = world.initial_state()
    grid = torch.from_numpy(state.grid)[None]
    targets = torch.from_numpy(target_grid(world))[None]
    masks = masks_from_grids(grid, targets)
    np.testing.assert_array_equal(masks[0].numpy(), MaskEncoder(world)(state))
    with torch.no_grad():
        torch.testing.assert_close(net.stem_from_grids(grid, targets), net.stem(masks), atol=1e-5, rtol=1e-5)
        a = net(masks, torch.zeros(1, 25), torch.tensor([-1]))
        b = net.forward_grids(grid, targets, torch.zeros(1, 25), torch.tensor([-1]))
    torch.testing.assert_close(a[0], b[0], atol=1e-5, rtol=1e-5)


def test_forward_sequence_equals_stepping(world, net):
    state = world.initial_state()
    t, b = 3, 2
    grid = torch.from_numpy(state.grid).expand(t, b, 64, 64)
    targets = torch.from_numpy(target_grid(world)).expand(t, b, 64, 64)
    finished = torch.zeros(t, b, 25)
    prev = torch.tensor([[-1, -1], [4, 9], [9, 4]])
    with torch.no_grad():
        logits, values = net.forward_sequence(grid, targets, finished, prev)
        hidden = None
        for k in range(t):
            lk, vk, hidden = net.forward_grids(grid[k], targets[k], finished[k], prev[k], None, hidden)
            torch.testing.assert_close(lk, logits[k], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(vk, values[k], atol=1e-4, rtol=1e-5)


def test_evaluator_priors_cover_legal_actions_only(world, net):
    ev = NetworkEvaluator(net)
    state = world.initial_state()
    priors, value, hidden = ev.evaluate(world, state, ev.initial_hidden(), None)
    legal = world.legal_mask(state)
    assert priors.shape == (world.n, 5)
    assert np.all(priors[~legal] == 0) and np.all(priors[legal] > 0)
    assert priors.sum() == pytest.approx(1.0)
    assert isinstance(value, float)
    obj, prim = map(int, np.argwhere(legal)[0])
    world.step(state, obj, prim)
    priors2, _, hidden2 = ev.evaluate(world, state, hidden, (obj, prim))
    assert np.all(priors2[~world.legal_mask(state)] == 0) and priors2.sum() == pytest.approx(1.0)
    assert not torch.equal(hidden2[0], hidden[0])
    assert action_mask_flat(world, state).sum() == world.legal_mask(state).sum()


def test_checkpoint_round_trip_and_refusal(tmp_path, net):
    path = tmp_path / "net.safetensors"
    meta = {"data": "test", "seeds": [1, 2], "command": "pytest", "by_size": {5: 0.5, 10: 0.25}}
    save_checkpoint(path, net, meta)
    net2, meta2 = load_checkpoint(path)
    assert meta2 == meta and net2.config == net.config
    for (k, v), (k2, v2) in zip(net.state_dict().items(), net2.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    with pytest.raises(FileExistsError):
        save_checkpoint(path, net, meta)
    save_checkpoint(path, net, {"again": True}, overwrite=True)
    assert load_checkpoint(path)[1] == {"again": True}
    with pytest.raises(ValueError, match="safetensors"):
        save_checkpoint(tmp_path / "net.pt", net)


def test_the_training_state_round_trips_with_its_tensors_and_integer_keys(tmp_path, net):
    import copy

    net = copy.deepcopy(net)  # the fixture's network is shared: step a copy
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    for p in net.parameters():
        p.grad = torch.ones_like(p)
    optimizer.step()
    extra = {"optimizer": optimizer.state_dict(), "epoch": 3}
    save_checkpoint(tmp_path / "t.safetensors", net, {"stage": "il"}, extra=extra)
    _, _, back = load_checkpoint(tmp_path / "t.safetensors", with_extra=True)
    assert back["epoch"] == 3 and set(back["optimizer"]["state"]) == set(extra["optimizer"]["state"])
    again = torch.optim.Adam(net.parameters(), lr=1e-3)
    again.load_state_dict(back["optimizer"])
    first = next(iter(extra["optimizer"]["state"]))
    assert torch.equal(again.state_dict()["state"][first]["exp_avg"], extra["optimizer"]["state"][first]["exp_avg"])


def test_architecture_registry():
    assert "paper" in ARCHITECTURES
    assert make_config("paper", hidden_dim=64).hidden_dim == 64
    with pytest.raises(ValueError):
        make_config("nope")


class _Payload:
    """What a crafted checkpoint carries: unpickling it would create the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_pickle_checkpoint_is_never_unpickled_and_its_conversion_runs_no_code(tmp_path, net):
    from npmo.policies.network import convert_checkpoint

    path, marker = tmp_path / "evil.pt", tmp_path / "ran"
    payload = {"format": "npmo-policy-value-net/1", "config": {}, "state_dict": {}, "meta": {"x": _Payload(marker)},
               "extra": {}}
    torch.save(payload, path)
    with pytest.raises(ValueError, match="a pickle checkpoint of npmo 0.1.*npmo train convert"):
        load_checkpoint(path)
    with pytest.raises(ValueError, match="refused: the checkpoint names 'io.open'"):
        convert_checkpoint(path, tmp_path / "evil.safetensors")
    assert not marker.exists() and not (tmp_path / "evil.safetensors").exists()
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_text("not a checkpoint")
    with pytest.raises(ValueError, match="not an npmo policy-value checkpoint"):
        load_checkpoint(garbage)


def test_an_old_checkpoint_converts_to_the_same_weights(tmp_path, net):
    from dataclasses import asdict

    from npmo.policies.network import CHECKPOINT_FORMAT, convert_checkpoint

    old = tmp_path / "old.pt"
    torch.save({"format": CHECKPOINT_FORMAT, "config": asdict(net.config), "state_dict": net.state_dict(),
                "meta": {"stage": "il"}, "extra": {}}, old)
    convert_checkpoint(old, tmp_path / "new.safetensors")
    net2, meta = load_checkpoint(tmp_path / "new.safetensors")
    assert meta == {"stage": "il"} and all(torch.equal(a, b) for a, b in zip(net.state_dict().values(),
                                                                            net2.state_dict().values()))


def test_a_truncated_or_misshapen_checkpoint_is_one_line(tmp_path, net):
    """Found by fuzzing (then of the pickle format): a file cut short, a garbled one, one of the right
    format name but the wrong parts; each is the reader's one-line ValueError."""
    from safetensors.torch import save_file

    from npmo.policies.network import CHECKPOINT_FORMAT

    save_checkpoint(tmp_path / "whole.safetensors", net)
    raw = (tmp_path / "whole.safetensors").read_bytes()
    for name, data in (("empty.safetensors", b""), ("cut.safetensors", raw[:4097]),
                       ("half.safetensors", raw[: len(raw) // 2])):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ValueError, match="not an npmo policy-value checkpoint") as bad:
            load_checkpoint(tmp_path / name)
        assert "\n" not in str(bad.value) and str(tmp_path / name) in str(bad.value)
    save_file({"x": torch.zeros(1)}, str(tmp_path / "parts.safetensors"),
              metadata={"format": CHECKPOINT_FORMAT, "config": '{"nonsense": 1}', "meta": "{}"})
    with pytest.raises(ValueError, match="contents do not fit its format"):
        load_checkpoint(tmp_path / "parts.safetensors")
    with pytest.raises(FileNotFoundError):  # the commands say this one themselves
        load_checkpoint(tmp_path / "none.safetensors")
