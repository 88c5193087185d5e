"""Videos and frame sequences through the Predictor: the frames read in order, each segmented
as the Predictor segments it alone, an overlay video a player can decode, and bad inputs
refused with the file named. Videos are decoded here with PyAV directly, not with selseg's
reader."""

import json
import shutil
from pathlib import Path

import av
import numpy as np
import onnx
import pytest
from PIL import Image

import selseg
from selseg.api import ArgumentError
from selseg.cli.main import main
from selseg.data.errors import DatasetError
from selseg.deployment.graph_metadata import CLASS_TABLE_KEY, GraphError
from selseg.deployment.overlay import panel
from selseg.deployment.predictor import Predictor
from selseg.deployment.video import FrameSource, VideoWriter
from selseg.model.checkpoint import load_checkpoint
from tests.fakedata import write_segnet_tree

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


def decoded(path: Path) -> tuple[list[np.ndarray], float]:
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return [f.to_ndarray(format="rgb24") for f in container.decode(stream)], float(stream.average_rate)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """Six synthetic street frames (64 x 80) as an MP4 at 5 frames/s, and the fp32 graph."""
    tmp = tmp_path_factory.mktemp("video")
    root = write_segnet_tree(tmp / "frames", {"train": 6}, size=(64, 80))
    frames = [np.asarray(Image.open(f).convert("RGB")) for f in sorted((root / "train").iterdir())]
    with VideoWriter(tmp / "drive.mp4", 5) as writer:
        for frame in frames:
            writer.write(frame)
    graph = selseg.export_onnx(CHECKPOINT, out=tmp / "model.onnx", height=64, width=80).path
    return tmp / "drive.mp4", root / "train", graph


def test_each_frame_is_segmented_as_the_predictor_segments_it_alone(clip, tmp_path):
    video, _, graph = clip
    inputs, rate = decoded(video)
    assert len(inputs) == 6 and rate == 5
    alone = Predictor(graph, score="ood_decoder")
    threshold = float(np.quantile(alone(inputs[0]).score, 0.7))  # some pixels rejected, not all
    calls = []
    run = selseg.predict_video(graph, video, out=tmp_path, threshold=threshold, score="ood_decoder",
                               progress=lambda *c: calls.append(c))
    assert calls == [("predicting", i, 6) for i in range(7)]  # the MP4 says it holds 6 frames
    expected = [Predictor(graph, score="ood_decoder", threshold=threshold)(f) for f in inputs]
    assert run.frames == 6 and run.threshold == threshold
    assert run.rejected_fractions == [float(p.rejected.mean()) for p in expected]
    assert 0.2 < run.rejected_fractions[0] < 0.4
    outputs, out_rate = decoded(run.video)
    assert run.video == tmp_path / "drive_overlay.mp4" and len(outputs) == 6 and out_rate == 5
    assert outputs[0].shape == (64, 160, 3)  # overlay | heat map
    table = load_checkpoint(CHECKPOINT)[1].class_table
    for got, frame, p in zip(outputs, inputs, expected):
        want = panel(frame, p.seg_ids, p.score, table, p.rejected, threshold).astype(float)
        assert np.abs(got.astype(float) - want).mean() < 6  # H.264 at crf 20 is lossy, not this lossy
    record = json.loads(run.record.read_text())
    assert record["frames"] == 6 and [f["rejected_fraction"] for f in record["per_frame"]] == run.rejected_fractions
    assert record["network_seconds_median"] == run.network_seconds_quantile(0.5) > 0
    assert record["frames_per_second"] == pytest.approx(6 / record["seconds"])
    from selseg.provenance import cpu_model

    assert record["machine"]["cpu"] == cpu_model() and record["machine"]["cores"] >= 1  # frames/s hold on this CPU
    slower = selseg.predict_video(graph, video, out=tmp_path / "slow", fps=12.5, max_frames=3)
    assert decoded(slower.video)[1] == 12.5 and slower.frames == 3 and not slower.short  # fps: the video's rate
    assert sorted(p.name for p in (tmp_path / "slow").iterdir()) == ["drive_overlay.mp4", "drive_video.json"]


def test_a_frame_folder_is_a_sequence_in_natural_order(tmp_path):
    folder = tmp_path / "seq"
    folder.mkdir()
    for i, value in ((10, 200), (2, 100), (1, 50)):  # written out of order; "frame_10" sorts before "frame_2" as text
        Image.fromarray(np.full((32, 40, 3), value, np.uint8)).save(folder / f"frame_{i}.png")
    source = FrameSource.open(folder, fps=4)
    assert source.count == 3 and source.fps == 4
    assert [int(f[0, 0, 0]) for f in source.frames()] == [50, 100, 200]
    run = selseg.predict_video(CHECKPOINT, folder, out=tmp_path / "out", fps=4, resize=(16, 24), max_frames=2)
    outputs, rate = decoded(run.video)
    assert run.video.name == "seq_overlay.mp4" and len(outputs) == 2 and rate == 4
    assert outputs[0].shape == (16, 48, 3) and run.threshold is None and run.rejected_fractions == [None, None]
    assert outputs[0][:, :24].mean() + 10 < outputs[1][:, :24].mean()  # grey 50 then grey 100, half blended


def test_the_heat_map_puts_the_threshold_mid_scale():
    from matplotlib import colormaps

    from selseg.deployment.overlay import heat

    score = np.array([[0.0, 0.01, 0.02, 0.51, 1.0]])
    magma = (colormaps["magma"]([0.0, 0.25, 0.5, 0.75, 1.0])[:, :3] * 255).astype(np.uint8)
    assert np.array_equal(heat(score, 0.02)[0], magma)
    assert np.array_equal(heat(score)[0], (colormaps["magma"](score[0])[:, :3] * 255).astype(np.uint8))


def test_odd_frame_sizes_are_padded_for_the_encoder(tmp_path):
    with VideoWriter(tmp_path / "odd.mp4", 3) as writer:
        for value in (30, 90):
            writer.write(np.full((33, 41, 3), value, np.uint8))
        with pytest.raises(ValueError, match="frame 2 is 20x20, the video's frames are 34x42"):
            writer.write(np.zeros((20, 20, 3), np.uint8))
    frames, _ = decoded(tmp_path / "odd.mp4")
    assert len(frames) == 2 and frames[0].shape == (34, 42, 3)
    with VideoWriter(tmp_path / "none.mp4", 3):
        pass
    assert not (tmp_path / "none.mp4").exists()  # no frames, no file
    assert abs(float(frames[1][:33, :41].mean()) - 90) < 3 and float(frames[1][33:, :].mean()) < 10


def test_bad_videos_and_sources_are_refused_with_the_file_named(clip, tmp_path, capsys):
    video, folder, graph = clip
    (tmp_path / "broken.mp4").write_bytes(b"not a video" * 20)
    with pytest.raises(DatasetError, match="broken.mp4: not a readable video"):
        selseg.predict_video(graph, tmp_path / "broken.mp4", out=tmp_path / "o")
    with pytest.raises(ArgumentError, match="is not a video file"):
        selseg.predict_video(graph, sorted(folder.iterdir())[0], out=tmp_path / "o")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="empty: no frames"):
        selseg.predict_video(graph, tmp_path / "empty", out=tmp_path / "o")
    with pytest.raises(ArgumentError, match="fps=0 must be"):
        selseg.predict_video(graph, video, out=tmp_path / "o", fps=0)
    assert main(["predict", "--checkpoint", str(graph), str(video), str(folder), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "is not a video (a folder is a frame sequence with video=True / --video)" in err and "Traceback" not in err
    assert main(["predict", "--checkpoint", str(graph), str(folder), "--fps", "3", "--out", str(tmp_path / "o")]) == 2
    assert "--fps and --max-frames are for videos" in capsys.readouterr().err


def test_frames_of_another_size_are_refused_and_leave_no_video(tmp_path):
    folder = tmp_path / "mixed"
    folder.mkdir()
    for i, size in enumerate(((32, 40), (32, 40), (48, 40))):
        Image.fromarray(np.full((*size, 3), 80, np.uint8)).save(folder / f"f{i}.png")
    with pytest.raises(DatasetError, match=r"f2.png: 48x40, the frames before it are 32x40: give resize"):
        selseg.predict_video(CHECKPOINT, folder, out=tmp_path / "out")
    assert list((tmp_path / "out").iterdir()) == []  # no partial video, no record
    run = selseg.predict_video(CHECKPOINT, folder, out=tmp_path / "out", resize=(32, 40))
    assert run.frames == 3 and len(decoded(run.video)[0]) == 3


def test_videos_of_one_name_get_names_of_their_own(clip, tmp_path):
    video, folder, graph = clip
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        shutil.copy(video, tmp_path / side / "drive.mp4")
    runs = selseg.predict_videos(graph, [tmp_path / "left" / "drive.mp4", tmp_path / "right" / "drive.mp4"],
                                 out=tmp_path / "out", max_frames=2)
    assert [r.video.name for r in runs] == ["left__drive_overlay.mp4", "right__drive_overlay.mp4"]
    with pytest.raises(ArgumentError, match="is a video: predict_video"):
        selseg.predict(graph, [video], out=tmp_path / "images")
    images, videos = selseg.api.prediction.split_inputs([folder, video], video=True)
    assert images == [] and videos == [folder, video]
    with pytest.raises(ArgumentError, match="neither a video file nor a folder of frames"):
        selseg.api.prediction.split_inputs([sorted(folder.iterdir())[0]], video=True)


def test_the_cli_streams_a_folder_with_video_and_prints_the_rate(clip, tmp_path, capsys):
    _, folder, graph = clip
    assert main(["predict", "--checkpoint", str(graph), str(folder), "--video", "--threshold", "0.5",
                 "--out", str(tmp_path), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "6 frames ->" in printed and "frames/s overall; network" in printed and "p95" in printed
    from selseg.provenance import cpu_model

    assert f"ms; on {cpu_model()}, " in printed and " cores" in printed
    assert len(decoded(tmp_path / "train_overlay.mp4")[0]) == 6


def test_a_graph_carries_its_class_table_and_predicts_what_the_checkpoint_predicts(clip, tmp_path):
    _, folder, graph = clip
    table = load_checkpoint(CHECKPOINT)[1].class_table
    props = {p.key: p.value for p in onnx.load(str(graph)).metadata_props}
    assert json.loads(props[CLASS_TABLE_KEY]) == table.to_dict()
    assert Predictor(graph).class_table == table
    selseg.predict(graph, [folder], out=tmp_path / "onnx", threshold=0.5)
    selseg.predict(CHECKPOINT, [folder], out=tmp_path / "ckpt", threshold=0.5)
    for ids in sorted((tmp_path / "ckpt").glob("*_seg_ids.png")):
        a, b = np.asarray(Image.open(ids)), np.asarray(Image.open(tmp_path / "onnx" / ids.name))
        assert (a == b).mean() >= 0.999
    stripped = onnx.load(str(graph))
    del stripped.metadata_props[:]
    onnx.save(stripped, str(tmp_path / "old.onnx"))
    with pytest.raises(GraphError, match="old.onnx: the graph carries no class table"):
        selseg.predict(tmp_path / "old.onnx", [folder], out=tmp_path / "old")
    (tmp_path / "junk.onnx").write_bytes(b"\x00" * 64)
    with pytest.raises(GraphError, match="junk.onnx: not a readable ONNX graph"):
        Predictor(tmp_path / "junk.onnx")


def test_export_copies_the_calibration_so_a_graph_rejects_at_a_coverage(tmp_path):
    frames = write_segnet_tree(tmp_path / "id", {"val": 3}, size=(48, 64))
    labels = tmp_path / "labels"  # raw ids 0-4 are the class ids; the void id 5 becomes the ignore id
    labels.mkdir()
    for f in (frames / "valannot").iterdir():
        raw = np.asarray(Image.open(f))
        Image.fromarray(np.where(raw == 5, 255, raw).astype(np.uint8)).save(labels / f.name)
    ckpt = tmp_path / "model.ckpt"
    shutil.copy2(CHECKPOINT, ckpt)
    cal = selseg.calibrate(ckpt, images=frames / "val", labels=labels)
    result = selseg.export_onnx(ckpt, out=tmp_path / "model.onnx", height=48, width=64)
    assert result.calibrations == [tmp_path / "model.onnx.calibration.json"]
    run = selseg.predict(result.path, [frames / "val"], out=tmp_path / "p", coverage=0.8)
    assert run.threshold == cal.coverage_threshold("ood_decoder", 0.8)
    cal.path.unlink()  # a checkpoint without a calibration exported over the same graph: no stale thresholds
    assert selseg.export_onnx(ckpt, out=tmp_path / "model.onnx", height=48, width=64, overwrite=True).calibrations == []
    assert not (tmp_path / "model.onnx.calibration.json").exists()
    assert sorted(p.name for p in tmp_path.glob("*model.onnx*")) == ["model.onnx"]  # no partial graph left
