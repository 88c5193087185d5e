"""experiments/table1_markdown.py: the docs' compact table from a summary.json."""

from tests.experiment.scripts import load_script


def load():
    return load_script("table1_markdown")


def entry(group, numbers, per_seed, interval, wall):
    return {"score": "ood_decoder", "group": group, "seeds": list(range(len(wall))), "numbers": numbers,
            "per_seed": per_seed, "interval_seed0": interval, "wall_time_s": wall}


def test_two_seeds_show_mean_each_seed_and_the_first_seeds_interval():
    ood = entry("main", {"best_iou": 0.5, "val_iou": 0.45, "auroc": 0.9, "ap": 0.7, "fpr95": 0.3},
                {"best_iou": [0.4, 0.6], "val_iou": [0.45, 0.45], "auroc": [0.9, 0.9], "ap": [0.7, 0.7], "fpr95": [0.3, 0.3]},
                {"best_iou": [0.38, 0.42]}, [600.0, 660.0])
    cov = entry("main", {"miou": 0.37, "miou@0.6": 0.4, "aurc": 0.1}, {"miou": [0.37], "miou@0.6": [0.4], "aurc": [0.1]},
                {"miou@0.6": [0.39, 0.41]}, [600.0])
    ablation = dict(ood, group="ablation")
    summary = {"coco": {"r": ood, "a": ablation}, "shapes": {"r": ood}, "mixed": {}, "coverage": {"r": cov, "a": cov}}
    text = load().table(summary, "main")
    row = text.splitlines()[2]
    assert row.startswith("| r | ood_decoder | 2 | 0.500 (0.400, 0.600) [0.38, 0.42] | 0.450 (0.450, 0.450) |")
    assert "| 0.500 (0.400, 0.600) / 0.700 (0.700, 0.700) | n/a |" in row  # shapes; mixed has no entry
    assert row.endswith("| 0.370 | 0.400 [0.39, 0.41] | 0.100 | 10.0 / 11.0 min |")
    assert len(text.splitlines()) == 3 and "| a |" in load().table(summary, "ablation")


def test_validation_table_shows_the_validation_numbers_and_marks_missing_ones():
    ood = entry("main", {"validation.best_iou": 0.3, "validation.ap": 0.5},
                {"validation.best_iou": [0.2, 0.4], "validation.ap": [0.5, 0.5]}, {}, [600.0, 600.0])
    old = entry("main", {"best_iou": 0.1}, {"best_iou": [0.1]}, {}, [600.0])  # summarised before the numbers existed
    cov = entry("main", {"validation.miou": 0.41, "validation.aurc": 0.09},
                {"validation.miou": [0.41, None], "validation.aurc": [0.09, None]}, {}, [600.0, 600.0])
    summary = {"coco": {"r": ood, "o": old}, "shapes": {"r": old}, "mixed": {}, "coverage": {"r": cov, "o": old}}
    lines = load().validation_table(summary, "main").splitlines()
    assert lines[2] == ("| r | ood_decoder | 2 | 0.300 (0.200, 0.400) / 0.500 (0.500, 0.500) | n/a / n/a | n/a "
                        "| 0.410 (0.410, n/a) | 0.090 (0.090, n/a) |")
    assert lines[3] == "| o | ood_decoder | 1 | n/a / n/a | n/a | n/a | n/a | n/a |"


def test_a_coco_soft_task_adds_its_column_and_rows_without_it_say_n_a():
    ood = entry("main", {"best_iou": 0.5, "ap": 0.7}, {"best_iou": [0.5], "ap": [0.7]}, {}, [600.0])
    soft = entry("main", {"best_iou": 0.25, "ap": 0.35}, {"best_iou": [0.25], "ap": [0.35]}, {}, [600.0])
    cov = entry("main", {"miou": 0.37}, {"miou": [0.37]}, {}, [600.0])
    summary = {"coco": {"r": ood, "s": ood}, "shapes": {}, "mixed": {}, "coverage": {"r": cov, "s": cov},
               "coco-soft": {"r": soft}}
    lines = load().table(summary, "main").splitlines()
    assert "| mixed: best IoU / AP | COCO soft: best IoU / AP | test mIoU |" in lines[0] and lines[1].count("---") == 15
    assert "| n/a | 0.250 / 0.350 | 0.370 |" in lines[2] and "| n/a | n/a / n/a | 0.370 |" not in lines[2]
    assert "| n/a | n/a | 0.370 |" in lines[3]  # s has no coco-soft entry
    assert "COCO soft" not in load().table({k: v for k, v in summary.items() if k != "coco-soft"}, "main")


def test_the_shift_table_reads_pool_hardest_families_and_coco_shifted():
    module = load()
    cov = (lambda at60, miou, interval: entry("main", {"miou@0.6": at60, "miou": miou}, {"miou@0.6": [at60], "miou": [miou]},
                                                {"miou@0.6": interval}, [600.0]))
    summary = {"coverage": {"r": cov(0.66, 0.46, [0.64, 0.68])}, "coverage-shifted": {"r": cov(0.40, 0.30, [0.38, 0.41])},
               "coverage-hardest": {"r": cov(0.15, 0.13, [0.14, 0.16])},
               "coverage-shifted/noise": {"r": cov(0.25, 0.2, None)}, "coverage-shifted/colour": {"r": cov(0.56, 0.5, None)},
               "coco-shifted": {"r": entry("main", {"best_iou": 0.09, "ap": 0.1}, {"best_iou": [0.09], "ap": [0.1]}, {},
                                           [600.0])}}
    row = module.shift_table(summary, "main").splitlines()[2]
    assert row == ("| r | ood_decoder | 1 | 0.660 [0.64, 0.68] (0.460) | 0.400 [0.38, 0.41] (0.300) "
                   "| 0.150 [0.14, 0.16] (0.130) | 0.250 | n/a | n/a | n/a | 0.560 | 0.090 / 0.100 |")


def test_the_real_shift_table_reads_idd_its_hardest_quarter_and_the_failure_columns():
    module = load()
    cov = (lambda at60, miou, interval, **more: entry("main", {"miou@0.6": at60, "miou": miou, **more},
                                                      {"miou@0.6": [at60], "miou": [miou]}, {"miou@0.6": interval}, [600.0]))
    summary = {"coverage": {"r": cov(0.67, 0.47, [0.65, 0.69]), "c": cov(0.6, 0.4, None)},
               "coverage-idd": {"r": cov(0.55, 0.44, [0.54, 0.56], aurc=0.09, eaurc=0.052, **{"frames.spearman": 0.65})},
               "coverage-idd-hardest": {"r": cov(0.47, 0.38, [0.45, 0.48])}}
    lines = module.real_shift_table(summary, "main").splitlines()
    assert lines[2] == ("| r | ood_decoder | 1 | 0.670 [0.65, 0.69] (0.470) | 0.550 [0.54, 0.56] (0.440) "
                        "| 0.470 [0.45, 0.48] (0.380) | 0.090 | 0.052 | 0.650 |")
    assert len(lines) == 3  # c has no IDD evaluation
