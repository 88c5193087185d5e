"""A calibration's thresholds hold for one class table at one resolution: ``mismatch`` says
why they do not (predict and evaluate both refuse through it)."""

from selseg.evaluation.calibration import Calibration


def _calibration(class_table="camvid", resize=(180, 240)):
    return Calibration(checkpoint="run/stage2.ckpt", class_table=class_table, validation_images="val",
                       validation_labels="valannot", image_count=3, tpr=0.95,
                       resize=list(resize) if resize else None)


def test_mismatch_names_the_class_table_then_the_resize():
    cal = _calibration()
    assert cal.mismatch("camvid", (180, 240), "predicting") is None
    assert cal.mismatch("camvid", [180, 240], "predicting") is None  # a list and a tuple are the same size
    reason = cal.mismatch("cityscapes", (180, 240), "predicting")
    assert "class table 'camvid'" in reason and "'cityscapes'" in reason
    reason = cal.mismatch("camvid", (360, 480), "evaluating")
    assert "resize [180, 240], evaluating at [360, 480]" in reason
    assert "resize [180, 240], predicting at None" in cal.mismatch("camvid", None, "predicting")
    unresized = _calibration(resize=None)
    assert unresized.mismatch("camvid", None, "evaluating") is None
    assert "resize None, evaluating at [180, 240]" in unresized.mismatch("camvid", (180, 240), "evaluating")


def test_a_size_refusal_says_which_resize_to_give():
    assert "give --resize 180 240 (resize=[180, 240]), or calibrate at [360, 480]" in _calibration().mismatch(
        "camvid", (360, 480), "evaluating")
    assert "leave --resize out (resize=None)" in _calibration(resize=None).mismatch("camvid", (90, 120), "predicting")
