"""ROS bags in and out (selseg.deployment.bags, selseg.api.bag_prediction): bags of all three
kinds generated here, every encoding read back to the pixels written, stamps and frame ids
kept, and ``predict --bag`` giving the labels the folder path gives on the same frames."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from selseg.api.arguments import ArgumentError
from selseg.deployment.bags import BAG_FORMATS, BagError, BagWriter, bag_format, image_topics, output_topic, read_frames

RNG = np.random.default_rng(0)
FRAMES = [RNG.integers(0, 255, (24, 32, 3), dtype=np.uint8) for _ in range(3)]
STAMPS = [(100, 5), (100, 500_000_000), (101, 7)]
RECEIVED = [2_000_000_000, 1_000_000_000, 3_000_000_000]  # out of order: the receive times are the bag's order


def bag_path(tmp: Path, fmt: str, name: str = "in") -> Path:
    return tmp / (f"{name}.bag" if fmt == "rosbag1" else name)


def write_camera_bag(path: Path, fmt: str) -> Path:
    """One topic per encoding, three frames each."""
    with BagWriter(path, fmt) as w:
        for frame, stamp, received in zip(FRAMES, STAMPS, RECEIVED):
            where = (received, stamp, "camera_optical")
            w.write_image("/cam/rgb", *where, frame, "rgb8")
            w.write_image("/cam/bgr", *where, frame[:, :, ::-1], "bgr8")
            w.write_image("/cam/rgba", *where, np.dstack([frame, np.full(frame.shape[:2], 9, np.uint8)]), "rgba8")
            w.write_image("/cam/bgra", *where, np.dstack([frame[:, :, ::-1], np.zeros(frame.shape[:2], np.uint8)]),
                          "bgra8")
            w.write_image("/cam/mono", *where, frame[:, :, 0], "mono8")
            w.write_compressed("/cam/png/compressed", *where, frame, "png")
            w.write_compressed("/cam/jpeg/compressed", *where, frame, "jpeg")
            w.write_image("/cam/depth", *where, frame[:, :, 0].astype(np.uint16), "16UC1")
    return path


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_every_encoding_reads_back_as_written_with_its_stamps(tmp_path, fmt):
    bag = write_camera_bag(bag_path(tmp_path, fmt), fmt)
    assert bag_format(bag) == fmt
    topics = image_topics(bag)
    assert topics["/cam/rgb"] == ("sensor_msgs/msg/Image", 3) and topics["/cam/jpeg/compressed"][1] == 3
    expected = {"/cam/rgb": FRAMES, "/cam/bgr": FRAMES, "/cam/rgba": FRAMES, "/cam/bgra": FRAMES,
                "/cam/png/compressed": FRAMES, "/cam/mono": [np.repeat(f[:, :, :1], 3, axis=2) for f in FRAMES]}
    order = np.argsort(RECEIVED)  # read in receive order, each keeping its own header stamp
    for topic, frames in expected.items():
        got = list(read_frames(bag, [topic]))
        assert [g.timestamp for g in got] == sorted(RECEIVED)
        assert [g.stamp for g in got] == [STAMPS[i] for i in order] and {g.frame_id for g in got} == {"camera_optical"}
        for g, i in zip(got, order):
            assert np.array_equal(g.rgb, frames[i]), topic
    jpeg = list(read_frames(bag, ["/cam/jpeg/compressed"]))
    for g, i in zip(jpeg, order):  # what PIL's JPEG at the writer's quality makes of the frame
        buffer = __import__("io").BytesIO()
        Image.fromarray(FRAMES[i]).save(buffer, format="JPEG", quality=90)
        assert np.array_equal(g.rgb, np.asarray(Image.open(buffer).convert("RGB")))
    with pytest.raises(BagError, match=r"encoding '16UC1' cannot be read"):
        list(read_frames(bag, ["/cam/depth"]))
    with pytest.raises(BagError, match=r"no image topic /cam/nothing; its image topics: /cam/bgr \(Image, 3 messages\)"):
        list(read_frames(bag, ["/cam/nothing"]))


def test_what_is_not_a_bag_is_named(tmp_path):
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(BagError, match=r"x.txt: not a bag"):
        bag_format(tmp_path / "x.txt")
    (tmp_path / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 40)
    with pytest.raises(BagError, match=r"broken.bag: not a readable bag"):
        image_topics(tmp_path / "broken.bag")


def _digest(path: Path) -> str:
    files = sorted(p for p in ([path] if path.is_file() else path.rglob("*")) if p.is_file())
    return hashlib.sha256(b"".join(p.read_bytes() for p in files)).hexdigest()


@pytest.fixture(scope="module")
def network(tmp_path_factory):
    from tests.fakedata import tiny_camvid_checkpoint

    return tiny_camvid_checkpoint(tmp_path_factory.mktemp("bagnet"))[0]


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_predict_on_a_bag_writes_a_bag_of_its_kind_with_the_folder_path_s_labels(tmp_path, fmt, network):
    from selseg.api.bag_prediction import predict_bag
    from selseg.api.prediction import predict

    bag = write_camera_bag(bag_path(tmp_path, fmt), fmt)
    before = _digest(bag)
    out = bag_path(tmp_path, fmt, "out")
    run = predict_bag(network, bag, ["/cam/rgb", "/cam/png/compressed"], out=out, threshold=0.5, copy_input=True)
    assert run.frames == {"/cam/rgb": 3, "/cam/png/compressed": 3} and _digest(bag) == before  # input untouched
    assert bag_format(out) == fmt
    topics = image_topics(out)
    for t in ("/cam/rgb", "/cam/png/compressed"):
        assert topics[output_topic(t, "labels")][1] == 3 and topics[output_topic(t, "overlay")][1] == 3
        assert topics[output_topic(t, "rejected")][1] == 3 and t in topics  # --copy-input
    # the folder path on the same frames
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(FRAMES):
        Image.fromarray(f).save(folder / f"{i}.png")
    predict(network, [folder], out=tmp_path / "pred", threshold=0.5)
    order = np.argsort(RECEIVED)
    labels = list(read_frames(out, [output_topic("/cam/rgb", "labels")]))
    for got, i in zip(labels, order):
        folder_ids = np.asarray(Image.open(tmp_path / "pred" / f"{i}_seg_ids.png"))
        assert np.array_equal(got.rgb[:, :, 0], folder_ids) and got.stamp == STAMPS[i]
        assert got.frame_id == "camera_optical"
    record = json.loads(Path(f"{out}.selseg.json").read_text())
    assert record["frames"] == {"/cam/rgb": 3, "/cam/png/compressed": 3} and record["threshold"] == 0.5
    # an existing output is refused without overwrite, and replaced whole with it
    with pytest.raises(ArgumentError, match=r"exists; give overwrite"):
        predict_bag(network, bag, ["/cam/rgb"], out=out)
    predict_bag(network, bag, ["/cam/mono"], out=out, overwrite=True)
    assert set(image_topics(out)) == {output_topic("/cam/mono", w) for w in ("labels", "score", "overlay")}


def test_predict_on_a_bag_into_a_folder_names_files_by_stamp(tmp_path, network):
    from selseg.api.bag_prediction import predict_bag

    bag = write_camera_bag(tmp_path / "in.bag", "rosbag1")
    predict_bag(network, bag, ["/cam/rgb"], out=tmp_path / "frames", out_format="folder")
    names = sorted(p.name for p in (tmp_path / "frames").glob("*_seg_ids.png"))
    assert names == sorted(f"cam_rgb_{s}_{n:09d}_seg_ids.png" for s, n in STAMPS)
    with pytest.raises(ArgumentError, match=r"a ROS 1 bag is a file named NAME.bag"):
        predict_bag(network, bag, ["/cam/rgb"], out=tmp_path / "x", out_format="rosbag1")
    with pytest.raises(ArgumentError, match=r"would write into the input bag"):
        predict_bag(network, bag, ["/cam/rgb"], out=bag, overwrite=True)


def test_the_command_line_takes_a_bag(tmp_path, network, capsys):
    from selseg.cli.main import main

    bag = write_camera_bag(tmp_path / "in", "rosbag2-mcap")
    assert main(["predict", "--checkpoint", str(network), "--bag", str(bag), "--topic", "/cam/bgr",
                 "--out", str(tmp_path / "out"), "--threshold", "0.4"]) == 0
    assert "3 frames (/cam/bgr 3) -> " in capsys.readouterr().out and bag_format(tmp_path / "out") == "rosbag2-mcap"
    assert main(["predict", "--checkpoint", str(network), "--bag", str(bag), "--topic", "/cam/none",
                 "--out", str(tmp_path / "out2")]) == 2
    assert "no image topic /cam/none; its image topics:" in capsys.readouterr().err
    assert main(["predict", "--checkpoint", str(network), "--bag", str(bag), "--topic", "/cam/depth",
                 "--out", str(tmp_path / "out3")]) == 2
    err = capsys.readouterr().err
    assert "encoding '16UC1' cannot be read" in err and not (tmp_path / "out3").exists()
    assert not (tmp_path / "out3.partial").exists()


def write_long_bag(path: Path, fmt: str, frames: int = 12) -> Path:
    """rgb8 frames on one topic written in pieces, as a recorder writes them: a ROS 1 chunk per
    message; MCAP frames of just over 1 MiB (rosbags closes an MCAP chunk at 1 MiB)."""
    writer = BagWriter(path, fmt)
    size = (360, 1000) if fmt == "rosbag2-mcap" else (8, 10)
    with writer:
        if fmt == "rosbag1":
            writer._writer.chunk_threshold = 1
        for i in range(frames):
            writer.write_image("/cam/rgb", 1_000 + i, (i, 0), "cam", np.full((*size, 3), i % 256, np.uint8), "rgb8")
    return path


def _cut(bag: Path, fmt: str, keep: float) -> None:
    """What a recorder that lost power leaves: the file cut short, ROS 2 without metadata.yaml."""
    data_file = bag if fmt == "rosbag1" else next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))
    data = data_file.read_bytes()
    data_file.write_bytes(data[: int(len(data) * keep)])
    if fmt != "rosbag1":
        (bag / "metadata.yaml").unlink()


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_a_bag_cut_off_mid_write_is_read_to_its_last_whole_message(tmp_path, fmt):
    bag = write_long_bag(bag_path(tmp_path, fmt), fmt)
    _cut(bag, fmt, 0.6 if fmt != "rosbag2-sqlite3" else 1.0)
    notes: list[str] = []
    got = list(read_frames(bag, ["/cam/rgb"], notes))
    assert 1 <= len(got) <= 12 and (len(got) < 12 or fmt == "rosbag2-sqlite3")
    for i, frame in enumerate(got):  # a prefix, each whole and stamped as written
        assert frame.stamp == (i, 0) and frame.timestamp == 1_000 + i and (frame.rgb == i).all()
    assert bag_format(bag) == fmt
    assert len(notes) == 1 and "cut off mid-write" in notes[0] and f"read {len(got)} whole messages" in notes[0]
    assert image_topics(bag)["/cam/rgb"][1] == len(got)


def test_a_sqlite_bag_whose_file_was_cut_says_what_can_be_read(tmp_path):
    """sqlite3 commits whole transactions, so a recorder that dies leaves a whole database
    without metadata.yaml (read above); a file cut through its pages is read while its pages
    answer, or refused in one line when it is damaged before its first message."""
    for keep, name in ((0.5, "half"), (0.98, "most")):
        bag = write_long_bag(tmp_path / name, "rosbag2-sqlite3", frames=200)
        _cut(bag, "rosbag2-sqlite3", keep)
        notes: list[str] = []
        try:
            got = list(read_frames(bag, ["/cam/rgb"], notes))
        except BagError as err:
            assert "cut off mid-write" in str(err) and "nothing of it can be read" in str(err)
            assert keep < 0.9
            continue
        assert 0 < len(got) < 200 and len(notes) == 1
        assert all(f.stamp == (i, 0) and (f.rgb == i % 256).all() for i, f in enumerate(got))


def test_predict_on_a_cut_bag_segments_its_whole_messages_and_warns(tmp_path, network, capsys):
    from selseg.cli.main import main

    bag = write_long_bag(tmp_path / "in.bag", "rosbag1")
    _cut(bag, "rosbag1", 0.6)
    read = len(list(read_frames(bag, ["/cam/rgb"])))
    assert main(["predict", "--checkpoint", str(network), "--bag", str(bag), "--topic", "/cam/rgb",
                 "--out", str(tmp_path / "out.bag")]) == 0
    captured = capsys.readouterr()
    assert f"{read} frames (/cam/rgb {read})" in captured.out
    assert "selseg: warning: " in captured.err and "cut off mid-write" in captured.err
    record = json.loads((tmp_path / "out.bag.selseg.json").read_text())
    assert record["frames"] == {"/cam/rgb": read} and "cut off mid-write" in record["warnings"][0]
    assert image_topics(tmp_path / "out.bag")[output_topic("/cam/rgb", "labels")][1] == read


@pytest.mark.parametrize("fmt, compression", [("rosbag1", "BZ2"), ("rosbag1", "LZ4"), ("rosbag2-mcap", "ZSTD")])
def test_compressed_chunks_of_a_cut_bag_are_read_too(tmp_path, fmt, compression):
    path = bag_path(tmp_path, fmt)
    writer = BagWriter(path, fmt)
    if fmt == "rosbag1":
        writer._writer.set_compression(writer._writer.CompressionFormat[compression])
        writer._writer.chunk_threshold = 1
    else:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode

        writer._writer.set_compression(CompressionMode.STORAGE, CompressionFormat[compression])
    size = (360, 1000) if fmt == "rosbag2-mcap" else (8, 10)
    with writer:
        for i in range(10):
            noise = np.random.default_rng(i).integers(0, 255, (*size, 3), dtype=np.uint8)  # chunks stay > 1 MiB
            writer.write_image("/cam/rgb", 1_000 + i, (i, 0), "cam", noise, "rgb8")
    _cut(path, fmt, 0.6)
    notes: list[str] = []
    got = list(read_frames(path, ["/cam/rgb"], notes))
    assert 1 <= len(got) < 10 and notes
    for i, frame in enumerate(got):
        assert frame.stamp == (i, 0)
        assert np.array_equal(frame.rgb, np.random.default_rng(i).integers(0, 255, (*size, 3), dtype=np.uint8))
