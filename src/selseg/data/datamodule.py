"""The Lightning DataModule: in-distribution training items (one dataset, or several mixed
with sampling weights) paired with OoD images, and the in-distribution validation split."""

from __future__ import annotations

import copy
from pathlib import Path

import lightning as L
import torch
from torch.utils.data import ConcatDataset, DataLoader, RandomSampler, WeightedRandomSampler

from selseg.data.class_map import ClassMap, get_class_map
from selseg.data.class_table import ClassTable, same_classes
from selseg.data.coarse_labels import CoarselyLabelled, LabelGroups
from selseg.data.errors import DatasetError
from selseg.data.frame_list import only_frames, read_frame_list
from selseg.data.formats import format_class_table, labelled_dataset
from selseg.data.frame_cache import CachedFrames, CachedImages
from selseg.data.image_folder import UnlabelledImageFolder
from selseg.data.paired_with_ood import WithOoDImage
from selseg.data.resumable_loader import ResumableLoader
from selseg.data.scan_cache import ScanRecords
from selseg.data.transforms import OoDImageTransform, PairedTransform


def build_labelled(data_cfg, split: str, transform=None):
    """The in-distribution split ``split`` described by a DataConfig."""
    d = data_cfg.in_dist
    return labelled_dataset(d.format, d.root, split, d.class_table, transform)


def eval_transform(data_cfg) -> PairedTransform:
    return PairedTransform(resize=data_cfg.in_dist.resize or data_cfg.resize)


def mixing_weights(sizes: list[int], weights: list[float]) -> torch.Tensor:
    """Per-item sampling weights of concatenated datasets so that dataset ``d`` supplies the
    share ``weights[d] / sum(weights)`` of the samples, whatever its size."""
    total = sum(weights)
    return torch.cat([torch.full((n,), w / total / n, dtype=torch.float64) for n, w in zip(sizes, weights)])


def mixed_pixel_counts(counts: list[torch.Tensor], weights: list[float]) -> torch.Tensor:
    """[K] class pixel counts of datasets drawn in the shares ``weights``: each dataset's class
    frequencies weighted by its share, scaled to the total pixel count (one dataset: its counts
    unchanged). The frequencies of training samples, whatever the datasets' sizes and frame
    sizes."""
    if len(counts) == 1:
        return counts[0]
    total = sum(float(c.sum()) for c in counts)
    share = torch.tensor(weights, dtype=torch.float64) / sum(weights)
    return total * sum(s * c.double() / c.sum() for s, c in zip(share, counts))


def check_crop_fits(dataset, crop: tuple[int, int]) -> None:
    """A DatasetError naming the split when one of its (scanned) frames is smaller than ``crop``."""
    small = [size for size in getattr(dataset, "frame_sizes", {})
             if any(c > int(v) for c, v in zip(crop, size.split("x")))]
    if small:
        raise DatasetError(f"{dataset.root}/{dataset.split}: frames of {', '.join(small)} are smaller than "
                           f"data.crop_size {list(crop)} (no resize is set): lower the crop or set data.resize")


class SelSegDataModule(L.LightningDataModule):
    """Builds and checks the datasets once, in the constructor, so a wrong path or a bad file
    fails before any training starts.

    The labels are in :attr:`class_table` (data.in_dist's); the network's classes are
    :attr:`network_table`: the same table, or with ``data.label_map`` the map's source
    (:attr:`class_map`, whose target must be :attr:`class_table`).

    Args:
        data_cfg: a :class:`~selseg.config.DataConfig`.
        scans_from: a run folder's ``dataset_scans.json``: splits whose files are unchanged
            since it was written are not read again (DDP ranks > 0, resumed runs); what was
            used is in :attr:`scans`, for :meth:`~selseg.data.scan_cache.ScanRecords.write`.
        cache_dir: with ``data.cache_frames``, the training frames and OoD images are decoded
            (and resized) once into this folder when training starts
            (:mod:`selseg.data.frame_cache`); None: decoded for every sample.
    """

    def __init__(self, data_cfg, scans_from: str | Path | None = None, cache_dir: str | Path | None = None) -> None:
        super().__init__()
        self.cfg = data_cfg
        self.cache_dir = None if cache_dir is None or not data_cfg.cache_frames else Path(cache_dir)
        self._items = None
        self.scans = ScanRecords(scans_from)
        self.class_table: ClassTable = format_class_table(data_cfg.in_dist.format, data_cfg.in_dist.class_table)
        self.class_map: ClassMap | None = None
        self.network_table: ClassTable = self.class_table
        if data_cfg.label_map is not None:
            self.class_map = get_class_map(data_cfg.label_map)
            if not same_classes(self.class_map.target, self.class_table):
                raise DatasetError(f"data.label_map {self.class_map.name} maps into {self.class_map.target.name!r}, but "
                                   f"the labels of {data_cfg.in_dist.root} are in {self.class_table.name!r}")
            self.network_table = self.class_map.source
        sources = [data_cfg.in_dist, *data_cfg.extra_in_dist]
        self._train_resizes = [d.resize or data_cfg.resize for d in sources]  # None: frames at their own size
        self.train_sets = [labelled_dataset(d.format, d.root, d.train_split, d.class_table, PairedTransform(
            resize=resize, crop=data_cfg.crop_size, hflip=data_cfg.hflip, scale=data_cfg.random_scale))
            for d, resize in zip(sources, self._train_resizes)]
        self.train_sets = [ds.part(d.train_part) if d.train_part else ds for d, ds in zip(sources, self.train_sets)]
        self.train_sets = [only_frames(ds, read_frame_list(d.train_frames), d.train_frames) if d.train_frames else ds
                           for d, ds in zip(sources, self.train_sets)]
        # datasets labelled in a coarser table train through groups of the network's classes
        maps = [None if d.label_map is None else get_class_map(d.label_map) for d in sources]
        for d, ds, m in zip(sources[1:], self.train_sets[1:], maps[1:]):
            if m is None and not same_classes(ds.class_table, self.class_table):
                raise DatasetError(f"{d.root}: its class table {ds.class_table.name!r} has other classes than "
                                   f"{self.class_table.name!r} of data.in_dist; mixed datasets need one label space "
                                   "or a label_map from data.in_dist's table into theirs")
            if m is not None and not (same_classes(m.source, self.class_table) and same_classes(m.target, ds.class_table)):
                raise DatasetError(f"{d.root}: label_map {m.name} must map data.in_dist's table "
                                   f"{self.class_table.name!r} into this dataset's {ds.class_table.name!r}")
        if any(maps) and self.class_map is not None:
            raise DatasetError("data.label_map (the whole training in a coarser table) and a label_map of "
                               "data.extra_in_dist cannot be combined")
        self.label_groups = LabelGroups.of(self.class_table.num_classes, [m for m in maps if m is not None])
        self._label_lookups = [self._label_lookup(d, m) for d, m in zip(sources, maps)]
        # no val_split: nothing is validated during training (the runner turns the loop off)
        self.val_set = None if data_cfg.in_dist.val_split is None else build_labelled(
            data_cfg, data_cfg.in_dist.val_split, eval_transform(data_cfg))
        ood_cfg = data_cfg.ood
        # part "none": training never reads an OoD image (the segmentation-only baseline)
        self.ood_set = None if ood_cfg.part == "none" else UnlabelledImageFolder(
            ood_cfg.root, ood_cfg.part, ood_cfg.holdout_fraction,
            OoDImageTransform(tuple(data_cfg.crop_size), tuple(ood_cfg.scale), data_cfg.hflip))
        n_train = sum(len(ds) for ds in self.train_sets)
        if n_train < data_cfg.batch_size:
            raise DatasetError(f"{self.train_set.root}/{self.train_set.split}: {n_train} images, "
                               f"fewer than one batch of {data_cfg.batch_size}")
        workers = data_cfg.num_workers
        self.dataset_pixel_counts = [ds.scan(data_cfg.verify_images, workers, self.scans) for ds in self.train_sets]
        for resize, ds in zip(self._train_resizes, self.train_sets):  # frames at their own size: the crop must fit each
            if resize is None:
                check_crop_fits(ds, tuple(data_cfg.crop_size))
        weights = [float(d.weight) for d in sources]
        # [K] class pixels as training draws them (the class weights' frequencies); with label
        # groups [K + G], a coarse dataset's pixels counted at their groups
        self.class_pixel_counts: torch.Tensor = mixed_pixel_counts(
            [self._at_training_ids(c, m) for c, m in zip(self.dataset_pixel_counts, maps)], weights)
        if self.val_set is not None:
            self.val_set.scan(data_cfg.verify_images, workers, self.scans)
        if self.ood_set is not None:
            self.ood_set.verify(data_cfg.verify_images)
        self.sample_weights = None if len(self.train_sets) == 1 else mixing_weights(
            [len(ds) for ds in self.train_sets], weights)

    def _label_lookup(self, d, class_map):
        """A 256-entry table applied to a training set's labels (None: used as they come): a
        coarse dataset's ids to training ids, and void to UNLABELLED_NOT_OOD where this dataset's
        void is not OoD though data.void_is_ood says it is."""
        void_is_ood = self.cfg.void_is_ood if d.void_is_ood is None else d.void_is_ood
        if void_is_ood and not self.cfg.void_is_ood:
            raise DatasetError(f"{d.root}: void_is_ood true needs data.void_is_ood true (a dataset's void can be "
                               "made not-OoD, not the other way)")
        if class_map is not None:
            return self.label_groups.lookup(class_map, void_is_ood)
        if void_is_ood == self.cfg.void_is_ood:
            return None
        return self.label_groups.lookup_void_not_ood()

    def _at_training_ids(self, counts: torch.Tensor, class_map) -> torch.Tensor:
        if not self.label_groups.groups:
            return counts
        if class_map is not None:
            return self.label_groups.pixel_counts(class_map, counts)
        return torch.cat([counts.double(), torch.zeros(len(self.label_groups.groups), dtype=torch.float64)])

    @property
    def training_id_names(self) -> list[str]:
        """The names of the training ids: the classes, then the label groups."""
        return [*self.class_table.class_names, *self.label_groups.names]

    @property
    def train_set(self):
        """The training split of ``data.in_dist`` (the first of :attr:`train_sets`)."""
        return self.train_sets[0]

    def training_items(self):
        """The training dataset: in-distribution items (concatenated when mixed), each with a
        random OoD image unless the OoD part is ``none``; from the frame cache when there is
        one (built at the first call)."""
        if self._items is None:
            sets, ood = self.train_sets, self.ood_set
            if self.cache_dir is not None:
                sets, ood = self._cached_sets()
            sets = [ds if lookup is None else CoarselyLabelled(ds, lookup) for ds, lookup in zip(sets, self._label_lookups)]
            in_dist = sets[0] if len(sets) == 1 else ConcatDataset(sets)
            self._items = in_dist if ood is None else WithOoDImage(in_dist, ood)
        return self._items

    def _cached_sets(self):
        """The training sets and OoD images decoded once into :attr:`cache_dir`: each set's
        resize done there, its random scale, crop and flip per sample (the same draws)."""
        c = self.cfg
        random_part = PairedTransform(crop=c.crop_size, hflip=c.hflip, scale=c.random_scale)
        sets = []
        for ds, resize in zip(self.train_sets, self._train_resizes):
            deterministic = copy.copy(ds)
            deterministic.transform = PairedTransform(resize=resize)
            sets.append(CachedFrames(deterministic, random_part, self.cache_dir, resize, c.num_workers))
        ood = None if self.ood_set is None else CachedImages(self.ood_set, self.cache_dir, c.num_workers)
        return sets, ood

    def train_dataloader(self) -> DataLoader:
        # mixed: an epoch draws as many samples as the datasets hold, in the configured shares
        items = self.training_items()
        sampler = RandomSampler(items) if self.sample_weights is None else WeightedRandomSampler(
            self.sample_weights, len(self.sample_weights), replacement=True)
        options = dict(batch_size=self.cfg.batch_size, drop_last=True, num_workers=self.cfg.num_workers,
                       persistent_workers=self.cfg.num_workers > 0, pin_memory=torch.cuda.is_available())
        if not self._epochs_are_whole_and_on_one_device():
            # under DDP Lightning shards the sampler across processes; its checkpoints hold no
            # loader state, so a resumed DDP run starts its interrupted epoch afresh
            return DataLoader(items, sampler=sampler, **options)
        # a checkpoint in the middle of an epoch continues it (selseg.data.resumable_loader)
        return ResumableLoader(items, sampler=sampler, **options)

    def _epochs_are_whole_and_on_one_device(self) -> bool:
        """Whether the trainer runs in one process and trains on every batch of an epoch: what
        :class:`ResumableLoader` records (with ``limit_train_batches`` or ``overfit_batches`` a
        Lightning epoch ends before the loader's)."""
        t = self.trainer
        if t is None:
            return True
        whole = isinstance(t.limit_train_batches, float) and t.limit_train_batches == 1.0 and not t.overfit_batches
        return whole and t.world_size == 1

    def val_dataloader(self) -> DataLoader | list:
        if self.val_set is None:
            return []
        return DataLoader(self.val_set, batch_size=self.cfg.val_batch_size, shuffle=False,
                          num_workers=self.cfg.num_workers, persistent_workers=self.cfg.num_workers > 0)
