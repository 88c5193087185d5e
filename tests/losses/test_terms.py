import math

import numpy as np
import pytest
import torch

from selseg.conventions import IGNORE_INDEX
from selseg.losses import (Criterion, enet_class_weights, kl_to_uniform, majority_downsample, ood_bce,
                           sample_balanced, weighted_cross_entropy)


def test_enet_weights_formula():
    counts = torch.tensor([70.0, 20.0, 10.0])
    w = enet_class_weights(counts)
    expected = [1 / math.log(1.02 + p) for p in (0.7, 0.2, 0.1)]
    torch.testing.assert_close(w, torch.tensor(expected), rtol=1e-6, atol=0)
    with pytest.raises(ValueError):
        enet_class_weights(torch.zeros(3))


def test_weighted_ce_against_manual():
    logits = torch.randn(2, 3, 4, 4)
    target = torch.randint(0, 3, (2, 4, 4))
    target[0, 0, :] = IGNORE_INDEX
    w = torch.tensor([1.0, 2.0, 3.0])
    log_p = torch.log_softmax(logits, 1)
    num = den = 0.0
    for b in range(2):
        for i in range(4):
            for j in range(4):
                t = int(target[b, i, j])
                if t != IGNORE_INDEX:
                    num += -w[t] * log_p[b, t, i, j]
                    den += w[t]
    assert weighted_cross_entropy(logits, target, w).item() == pytest.approx(float(num / den), rel=1e-5)
    all_ignored = torch.full((2, 4, 4), IGNORE_INDEX)
    assert weighted_cross_entropy(logits.requires_grad_(), all_ignored, w).item() == 0.0


def test_bce_ignores_unlabelled_pixels():
    logits = torch.randn(1, 1, 2, 2)
    target = torch.tensor([[[1, 0], [IGNORE_INDEX, 1]]], dtype=torch.uint8)
    x = logits[0, 0].flatten()[[0, 1, 3]]
    y = torch.tensor([1.0, 0.0, 1.0])
    manual = -(y * torch.log(torch.sigmoid(x)) + (1 - y) * torch.log(1 - torch.sigmoid(x))).mean()
    assert ood_bce(logits, target).item() == pytest.approx(manual.item(), rel=1e-5)


def test_failure_bce_targets_ood_and_wrongly_segmented_pixels():
    from selseg.losses.failure_bce import failure_bce

    ood_logits = torch.randn(1, 1, 2, 3, requires_grad=True)
    seg_logits = torch.tensor([[[[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                                [[0.0, 3.0, 0.0], [1.0, 1.0, 0.0]]]], requires_grad=True)  # argmax [[0,1,0],[1,1,0]]
    seg = torch.tensor([[[0, 0, IGNORE_INDEX], [1, IGNORE_INDEX, 0]]], dtype=torch.uint8)
    ood = torch.tensor([[[0, 0, 1], [0, IGNORE_INDEX, 0]]], dtype=torch.uint8)
    # right, wrong, OoD / right, void, right
    x = ood_logits[0, 0].flatten()[[0, 1, 2, 3, 5]]
    y = torch.tensor([0.0, 1.0, 1.0, 0.0, 0.0])
    manual = -(y * torch.log(torch.sigmoid(x)) + (1 - y) * torch.log(1 - torch.sigmoid(x))).mean()
    loss = failure_bce(ood_logits, seg_logits, seg.long(), ood)
    assert loss.item() == pytest.approx(manual.item(), rel=1e-5)
    loss.backward()
    assert seg_logits.grad is None and ood_logits.grad[0, 0, 1, 1] == 0  # no gradient into the segmenter or void
    # beside the OoD BCE with weight w, a wrong pixel's optimum is w / (1 + w)
    crit = Criterion({"bce": 1.0, "failure": 3.0})
    logit = torch.zeros(1, 1, 1, 1, requires_grad=True)
    optimiser = torch.optim.SGD([logit], lr=2.0)
    for _ in range(300):
        optimiser.zero_grad()
        out = crit({"ood_logits": logit, "seg_logits": torch.tensor([[[[0.0]], [[1.0]]]])},
                   torch.zeros(1, 1, 1, dtype=torch.long), torch.zeros(1, 1, 1, dtype=torch.uint8))
        out["loss"].backward()
        optimiser.step()
    assert torch.sigmoid(logit).item() == pytest.approx(0.75, abs=1e-3)


def test_kl_uniform_is_zero_for_flat_and_positive_otherwise():
    target = torch.ones(1, 2, 2, dtype=torch.uint8)
    assert kl_to_uniform(torch.zeros(1, 4, 2, 2), target).item() == pytest.approx(0.0, abs=1e-7)
    logits = torch.randn(1, 4, 2, 2)
    p = torch.softmax(logits, 1).permute(0, 2, 3, 1).reshape(-1, 4)
    manual = (0.25 * (torch.log(torch.tensor(0.25)) - torch.log(p))).sum(1).mean()
    assert kl_to_uniform(logits, target).item() == pytest.approx(manual.item(), rel=1e-5)


def test_majority_downsample_against_loop():
    g = np.random.default_rng(0)
    target = torch.from_numpy(g.choice([0, 1, IGNORE_INDEX], size=(2, 20, 27), p=[0.5, 0.3, 0.2]).astype(np.uint8))
    got = majority_downsample(target, (3, 4))
    for b in range(2):
        for i in range(3):
            for j in range(4):
                cell = target[b, i * 7:(i + 1) * 7, j * 7:(j + 1) * 7].flatten().tolist()
                counts = [cell.count(v) for v in (0, 1, IGNORE_INDEX)]
                assert int(got[b, i, j]) == (0, 1, IGNORE_INDEX)[int(np.argmax(counts))]


def test_sample_balanced():
    labels = torch.tensor([0] * 100 + [1] * 10 + [IGNORE_INDEX] * 50, dtype=torch.uint8)
    idx = sample_balanced(labels, 40, torch.Generator().manual_seed(0))
    picked = labels[idx]
    assert idx.numel() == 40 and len(set(idx.tolist())) == 40
    assert int((picked == 1).sum()) == 10 and int((picked == 0).sum()) == 30
    idx = sample_balanced(torch.tensor([0] * 100 + [1] * 100), 40)
    assert int((torch.tensor([0] * 100 + [1] * 100)[idx] == 1).sum()) == 20
    assert sample_balanced(labels, None).numel() == 110


def test_criterion_weights_and_named_terms():
    out = {"seg_logits": torch.randn(2, 3, 16, 16), "ood_logits": torch.randn(2, 1, 16, 16),
           "projections": torch.randn(2, 8, 2, 2)}
    seg = torch.randint(0, 3, (2, 16, 16))
    ood = torch.zeros(2, 16, 16, dtype=torch.uint8)
    ood[:, :8] = 1
    crit = Criterion({"ce": 1.0, "bce": 0.5, "oodcon": 2.0})
    terms = crit(out, seg, ood)
    assert set(terms) == {"ce", "bce", "oodcon", "loss"}
    assert terms["loss"].item() == pytest.approx(terms["ce"].item() + 0.5 * terms["bce"].item() + 2 * terms["oodcon"].item(), rel=1e-6)
    with pytest.raises(ValueError, match="subset"):
        Criterion({"focal": 1.0})


def test_criterion_streamed_oodcon_equals_dense():
    g = torch.Generator().manual_seed(0)
    out = {"seg_logits": torch.randn(2, 3, 16, 16, generator=g), "ood_logits": torch.randn(2, 1, 16, 16, generator=g),
           "projections": torch.randn(2, 8, 4, 4, generator=g)}
    seg = torch.randint(0, 3, (2, 16, 16), generator=g)
    ood = torch.zeros(2, 16, 16, dtype=torch.uint8)
    ood[:, :6] = 1
    dense = Criterion({"oodcon": 1.0}, max_vectors=None, oodcon_implementation="dense")(out, seg, ood)["oodcon"]
    streamed = Criterion({"oodcon": 1.0}, max_vectors=None, oodcon_implementation="streamed")(out, seg, ood)["oodcon"]
    assert streamed.item() == pytest.approx(dense.item(), rel=1e-6)
    with pytest.raises(ValueError, match="oodcon_implementation"):
        Criterion({"oodcon": 1.0}, oodcon_implementation="flash")


def test_criterion_heads_are_the_logits_its_terms_read():
    from selseg.losses.criterion import Criterion

    assert Criterion({"ce": 1.0, "oodcon": 1.0}).heads == ("seg_logits",)
    assert Criterion({"bce": 1.0}).heads == ("ood_logits",)
    assert Criterion({"oodcon": 1.0}).heads == ()
    assert Criterion({"failure": 1.0}).heads == ("seg_logits", "ood_logits")
    assert Criterion({"kl_uniform": 1.0, "bce": 1.0, "ce": 0.0}).heads == ("seg_logits", "ood_logits")
