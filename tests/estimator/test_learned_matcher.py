"""The learned matcher: numpy inference vs the torch network, invariances, edge cases."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator.matching.base import UNMATCHED_VARIANCE_M2, MatchInput
from estimator.matching.config import GnnConfig
from estimator.matching.features import frame_features
from estimator.matching.gnn import MatcherNet, collate, export_weights, import_weights
from estimator.matching.learned import (
    CONFIG_KEY,
    INDEX_KEY,
    PACKED_KEY,
    LearnedMatcher,
    default_weights_path,
    load_weights,
    save_weights,
)


def _frame(rng: np.random.Generator, p: int, d: int, seen: int) -> MatchInput:
    """p neighbours in front at 3-10 m and about the observer's height (the layout of the
    simulated formations the model was trained on), the first ``seen`` detected, d - seen
    fakes."""
    az = rng.uniform(-1.4, 1.4, p)
    dist = rng.uniform(3.0, 10.0, p)
    prior = np.stack([dist * np.cos(az), dist * np.sin(az), rng.normal(0.0, 0.3, p)], axis=1)
    true = prior + rng.normal(size=(p, 3)) * 0.1
    fakes = []
    u = prior / np.linalg.norm(prior, axis=1, keepdims=True)
    while len(fakes) < d - seen:  # fakes at least 20 degrees from every neighbour
        f = rng.normal(size=3) + [1.0, 0.0, 0.0]
        if np.max(u @ (f / np.linalg.norm(f))) < np.cos(np.deg2rad(20.0)):
            fakes.append(f)
    b = np.concatenate([true[:seen], np.reshape(fakes, (-1, 3))])
    b = b + rng.normal(size=b.shape) * 0.003
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    ranges = np.linalg.norm(true, axis=1)
    ranges[rng.random(p) < 0.1] = np.nan
    return MatchInput(prior, np.arange(1, p + 1), ranges, b, rng.uniform(0.01, 0.3, p))


@pytest.fixture(scope="module")
def shipped() -> LearnedMatcher:
    return LearnedMatcher()


def test_numpy_forward_equals_torch_on_the_shipped_weights(shipped: LearnedMatcher) -> None:
    weights, config = load_weights(default_weights_path())
    net = MatcherNet(GnnConfig.from_dict(config)).double()
    import_weights(net, weights)
    net.eval()
    rng = np.random.default_rng(0)
    for p, d, seen in [(15, 20, 12), (7, 8, 5), (3, 1, 1), (1, 2, 1), (4, 0, 0)]:
        inp = _frame(rng, p, d, seen)
        res = shipped.match(inp)
        with torch.no_grad():
            ft = frame_features(inp.prior_t, inp.prior_var, inp.ranges_m, inp.bearings)
            out = net(collate([ft], torch.float64))
        np.testing.assert_array_equal(res.assignment, out.assignment[0].numpy())
        np.testing.assert_allclose(res.position, out.position[0].numpy(), atol=1e-5, rtol=0)
        np.testing.assert_allclose(res.variance, out.variance[0].numpy(), atol=1e-5, rtol=1e-5)


def test_frames_of_an_unseen_scene_are_matched_well(shipped: LearnedMatcher) -> None:
    """Paper-style frames of a simulated scene outside the training set (seed 100950):
    match F1 >= 0.95, matched variances finite and below the unmatched value."""
    from swarm_runtime.training.data import paper_samples, training_scenes

    scene = training_scenes(1, start=950)[0]
    tp = fp = fn = 0
    for s in paper_samples(scene, np.random.default_rng(0), stride=5):
        f = s.features
        inp = MatchInput(f.prior_t, np.arange(len(f.prior_t)), s.ranges, f.bearings, s.prior_std**2)
        res = shipped.match(inp)
        truth = np.full(inp.n_priors, -1)
        truth[s.labels[s.labels >= 0]] = np.flatnonzero(s.labels >= 0)
        good = (res.assignment == truth) & (truth >= 0)
        tp += int(good.sum())
        fp += int((res.matched & (res.assignment != truth)).sum())
        fn += int(((truth >= 0) & ~good).sum())
        assert (res.variance[res.matched] < UNMATCHED_VARIANCE_M2).all()
    assert tp > 100
    assert 2 * tp / (2 * tp + fp + fn) >= 0.95


def test_permuting_detections_permutes_the_assignment(shipped: LearnedMatcher) -> None:
    rng = np.random.default_rng(2)
    inp = _frame(rng, 10, 14, 8)
    perm = rng.permutation(14)
    res = shipped.match(inp)
    res_p = shipped.match(
        MatchInput(inp.prior_t, inp.prior_ids, inp.ranges_m, inp.bearings[perm], inp.prior_var)
    )
    inv = np.argsort(perm)
    expected = np.where(res.assignment >= 0, inv[np.maximum(res.assignment, 0)], -1)
    np.testing.assert_array_equal(res_p.assignment, expected)
    np.testing.assert_allclose(res_p.position, res.position, atol=1e-9)
    np.testing.assert_allclose(res_p.variance, res.variance, rtol=1e-9)


def test_zero_detections_and_a_single_neighbour_are_well_formed(shipped: LearnedMatcher) -> None:
    rng = np.random.default_rng(3)
    none = _frame(rng, 5, 0, 0)
    res = shipped.match(none)
    assert (res.assignment == -1).all() and (res.variance == UNMATCHED_VARIANCE_M2).all()
    np.testing.assert_array_equal(res.position, none.prior_t)
    one = _frame(rng, 1, 3, 1)
    res1 = shipped.match(one)
    assert res1.assignment.shape == (1,) and res1.position.shape == (1, 3)
    assert np.isfinite(res1.position).all() and np.isfinite(res1.variance).all()
    empty = MatchInput(np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((2, 3)) + [1, 0, 0])
    assert shipped.match(empty).assignment.shape == (0,)
    no_var = _frame(rng, 4, 4, 3)
    res2 = shipped.match(
        MatchInput(no_var.prior_t, no_var.prior_ids, no_var.ranges_m, no_var.bearings)
    )
    assert np.isfinite(res2.position).all()


def test_weights_save_load_round_trip(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = MatcherNet(GnnConfig(layers=2, sinkhorn_iters=20))
    path = tmp_path / "w.npz"
    save_weights(path, export_weights(net), net.config.to_dict())
    weights, config = load_weights(path)
    assert GnnConfig.from_dict(config) == net.config
    other = MatcherNet(GnnConfig.from_dict(config))
    import_weights(other, weights)
    for (k, a), (k2, b) in zip(net.state_dict().items(), other.state_dict().items(), strict=True):
        assert k == k2
        torch.testing.assert_close(a, b)
    inp = _frame(np.random.default_rng(4), 6, 7, 5)
    ft = frame_features(inp.prior_t, inp.prior_var, inp.ranges_m, inp.bearings)
    with torch.no_grad():
        out = net(collate([ft]))
    res = LearnedMatcher(path).match(inp)
    np.testing.assert_array_equal(res.assignment, out.assignment[0].numpy())
    np.testing.assert_allclose(res.position, out.position[0].numpy(), atol=1e-4)


def test_bad_weights_file_gives_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="cannot read matcher weights"):
        LearnedMatcher(bad)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a matcher weights file"):
        LearnedMatcher(other)


def test_weights_earlier_layout_loads_the_same(tmp_path: Path) -> None:
    """Files of the earlier layout (one compressed float32 array per weight) still load,
    to the same values as the packed layout."""
    weights, config = load_weights(default_weights_path())
    old = tmp_path / "old.npz"
    arrays = {k: v.astype(np.float32) for k, v in weights.items()}
    arrays[CONFIG_KEY] = np.frombuffer(json.dumps(config).encode(), dtype=np.uint8)
    np.savez_compressed(old, **arrays)  # type: ignore[arg-type]
    got, got_config = load_weights(old)
    assert got_config == config
    assert list(got) == list(weights)
    for k, v in weights.items():
        np.testing.assert_array_equal(got[k], v)


def test_weights_damaged_index_is_a_clear_error(tmp_path: Path) -> None:
    weights, config = load_weights(default_weights_path())
    path = tmp_path / "w.npz"
    save_weights(path, weights, config)
    with np.load(path) as z:
        parts = {k: z[k] for k in z.files}
    parts[PACKED_KEY] = parts[PACKED_KEY][:-3]
    np.savez(path, **parts)
    with pytest.raises(ValueError, match="the file is damaged"):
        load_weights(path)
    parts.pop(INDEX_KEY)
    np.savez(path, **parts)
    with pytest.raises(ValueError, match="cannot read matcher weights"):
        load_weights(path)
