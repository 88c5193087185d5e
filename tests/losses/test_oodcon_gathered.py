"""Cross-rank OoDCon on 2 gloo ranks in real processes: each rank's loss and gradients against
one process over the concatenated batch (the ranks' mean loss = the single loss; each rank's
vector gradients / world size = the single process's gradients of those vectors)."""

import json

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from selseg.conventions import IGNORE_INDEX
from selseg.losses import oodcon_loss, streamed_oodcon_loss
from selseg.losses.feature_labels import sample_balanced

SIZES = (7, 12)  # vectors on rank 0, rank 1 (unequal: the gather pads)


def _data():
    g = torch.Generator().manual_seed(3)
    z = torch.randn(sum(SIZES), 5, generator=g, dtype=torch.float64)
    labels = torch.tensor([0, 1, 0, 0, IGNORE_INDEX, 1, 0, 0, 1, 1, 0, 0, 0, 1, IGNORE_INDEX, 0, 1, 0, 0],
                          dtype=torch.uint8)
    return z, labels


CASES = {"dense": (oodcon_loss, None), "streamed": (streamed_oodcon_loss, None),
         "dense-budget": (oodcon_loss, 9), "streamed-budget": (streamed_oodcon_loss, 9)}


def _rank(rank: int, world: int, init: str, out: str) -> None:
    from selseg.losses import Criterion
    from selseg.losses.oodcon_gathered import cross_rank_oodcon

    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    try:
        z, labels = _data()
        start = sum(SIZES[:rank])
        results = {}
        for name, (fn, budget) in CASES.items():
            mine = z[start:start + SIZES[rank]].clone().requires_grad_(True)
            loss = cross_rank_oodcon(mine, labels[start:start + SIZES[rank]], fn, 0.2, 0.25, budget, seed=11)
            loss.backward()
            results[name] = {"loss": loss.item(), "grad": mine.grad.tolist()}
        results["gathers"] = [Criterion({"oodcon": 1.0}).gathers(),
                              Criterion({"oodcon": 1.0}, gather_across_ranks=False).gathers()]
        with open(f"{out}/rank{rank}.json", "w") as f:
            json.dump(results, f)
    finally:
        dist.destroy_process_group()


@pytest.fixture(scope="module")
def ranks(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gloo")
    mp.spawn(_rank, args=(2, f"file://{tmp}/rendezvous", str(tmp)), nprocs=2, join=True)
    return [json.loads((tmp / f"rank{r}.json").read_text()) for r in range(2)]


@pytest.mark.parametrize("case", list(CASES))
def test_two_ranks_equal_one_process_over_the_concatenated_batch(ranks, case):
    fn, budget = CASES[case]
    z, labels = _data()
    z = z.clone().requires_grad_(True)
    chosen = sample_balanced(labels, budget, torch.Generator().manual_seed(11)).sort().values
    if budget is not None:
        assert chosen.numel() == budget  # the budget is the global batch's, not each rank's
    single = fn(z[chosen], labels[chosen] == 1, 0.2, 0.25)
    single.backward()
    got = [r[case] for r in ranks]
    assert sum(r["loss"] for r in got) / 2 == pytest.approx(single.item(), abs=1e-10)
    grads = torch.cat([torch.tensor(r["grad"], dtype=torch.float64) for r in got]) / 2
    torch.testing.assert_close(grads, z.grad, atol=1e-10, rtol=1e-8)
    assert z.grad.abs().sum() > 0
    # each rank's own loss is not the global one: the exchange did happen
    assert got[0]["loss"] != pytest.approx(single.item(), abs=1e-6)


def test_the_criterion_gathers_under_a_process_group_unless_told_not_to(ranks):
    from selseg.losses import Criterion

    assert [r["gathers"] for r in ranks] == [[True, False], [True, False]]
    assert not Criterion({"oodcon": 1.0}).gathers()  # one process: nothing to gather
