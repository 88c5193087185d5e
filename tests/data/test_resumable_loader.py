"""ResumableLoader: an epoch continued from a state taken in its middle hands out the batches
the uninterrupted epoch would have, and leaves the random streams where it would have."""

import pytest
import torch
from torch.utils.data import DataLoader, Dataset, RandomSampler, WeightedRandomSampler

from selseg.data.resumable_loader import ResumableLoader


class Augmented(Dataset):
    """Item i: its index and a draw from torch's stream (as an augmentation would draw)."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int):
        return {"index": i, "draw": torch.rand(())}


def batches(iterator, k=None):
    out = []
    for batch in iterator:
        out.append((batch["index"].tolist(), batch["draw"].tolist()))
        if k is not None and len(out) == k:
            break
    return out


def loader(n=23, weighted=False, batch_size=4):
    items = Augmented(n)
    sampler = WeightedRandomSampler(torch.linspace(0.1, 1.0, n), n) if weighted else RandomSampler(items)
    return ResumableLoader(items, sampler=sampler, batch_size=batch_size, drop_last=True)


def test_an_uninterrupted_run_draws_what_shuffle_true_drew():
    torch.manual_seed(3)
    plain = [batches(DataLoader(Augmented(23), batch_size=4, shuffle=True, drop_last=True)) for _ in range(3)]
    torch.manual_seed(3)
    ours = loader()
    assert [batches(ours) for _ in range(3)] == plain


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("k", [1, 3, 4])  # 5 batches an epoch (23 items, batches of 4, the last 3 dropped)
def test_an_epoch_continued_from_its_middle_hands_out_the_uninterrupted_batches(weighted, k):
    torch.manual_seed(0)
    first = loader(weighted=weighted)
    batches(first)  # epoch 1
    it = iter(first)
    head = batches(it, k)  # epoch 2, up to the checkpoint
    state, rng = first.state_dict(), torch.get_rng_state()
    rest = batches(it)
    later = batches(first)  # epoch 3
    after = torch.rand(5)

    # a fresh process: other draws first, then the checkpoint's random stream and loader state
    torch.manual_seed(123)
    resumed = loader(weighted=weighted)
    torch.rand(7)
    torch.set_rng_state(rng)
    resumed.load_state_dict(state)
    assert state["handed_out"] == k
    resumed_rest = batches(resumed)
    assert resumed_rest == rest and len(head) + len(resumed_rest) == len(resumed) == 5
    assert batches(resumed) == later
    assert torch.equal(torch.rand(5), after)


def test_between_epochs_the_state_is_empty_and_restores_nothing():
    torch.manual_seed(0)
    ours = loader()
    assert ours.state_dict() == {}
    it = iter(ours)
    batches(it, 5)  # every batch of the epoch handed out: a checkpoint here starts a new epoch
    assert ours.state_dict() == {}
    ours.load_state_dict({})
    assert len(batches(ours)) == 5


def test_a_state_of_another_training_set_is_refused():
    torch.manual_seed(0)
    ours = loader(n=23)
    batches(iter(ours), 2)
    state = ours.state_dict()
    with pytest.raises(ValueError, match=r"23 items of up to index \d+, batches of 4\) was not drawn for this "
                                         r"training set \(20 items, 20 an epoch, batches of 4\)"):
        loader(n=20).load_state_dict(state)
    with pytest.raises(ValueError, match="batches of 8"):
        loader(n=23, batch_size=8).load_state_dict(state)


@pytest.mark.parametrize("trainer, resumable", [
    (None, True),
    (dict(world_size=1, limit_train_batches=1.0, overfit_batches=0), True),
    (dict(world_size=2, limit_train_batches=1.0, overfit_batches=0), False),  # DDP shards the sampler
    (dict(world_size=1, limit_train_batches=0.5, overfit_batches=0), False),  # epochs end before the loader's
    (dict(world_size=1, limit_train_batches=1, overfit_batches=0), False),  # an int: one batch
    (dict(world_size=1, limit_train_batches=1.0, overfit_batches=2), False),
])
def test_the_datamodule_gives_a_resumable_loader_where_its_epochs_are_lightnings(tmp_path, trainer, resumable):
    from types import SimpleNamespace

    from selseg.config import load_config
    from selseg.data.datamodule import SelSegDataModule
    from tests.fakedata import write_ood_folder, write_segnet_tree

    cfg = load_config(None, [f"data.in_dist.root={write_segnet_tree(tmp_path / 'id')}",
                             f"data.ood.root={write_ood_folder(tmp_path / 'ood')}", "data.in_dist.class_table=synthetic_streets",
                             "data.crop_size=[32,32]", "data.batch_size=4", "stages.s1.losses={ce: 1.0}"])
    dm = SelSegDataModule(cfg.data)
    dm.trainer = None if trainer is None else SimpleNamespace(**trainer)
    got = dm.train_dataloader()
    assert isinstance(got, ResumableLoader) == resumable
    assert isinstance(got.sampler, RandomSampler) != resumable  # DDP: Lightning replaces a RandomSampler


def test_a_one_device_checkpoint_resumed_under_ddp_drops_the_loader_state():
    from types import SimpleNamespace

    from selseg.losses.criterion import Criterion
    from selseg.model.segmenter import build_model
    from selseg.training.module import SelSegModule

    def checkpoint():
        return {"state_dict": {f"model.{k}": v for k, v in module.model.state_dict().items()},
                "selseg_checkpoint_version": 2,
                "loops": {"fit_loop": {"state_dict": {"combined_loader": [{"order": torch.arange(4)}]}}}}

    module = SelSegModule(build_model(5, "test_resnet"), Criterion({"ce": 1.0}), None, ["encoder"], lr=1e-3,
                          weight_decay=0.0, max_steps=1, lr_schedule="constant", void_is_ood=True, num_classes=5)
    for world_size, kept in ((1, True), (2, False)):
        module._trainer = SimpleNamespace(world_size=world_size)
        ckpt = checkpoint()
        module.on_load_checkpoint(ckpt)
        assert ("combined_loader" in ckpt["loops"]["fit_loop"]["state_dict"]) == kept
