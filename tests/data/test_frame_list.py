import json

import pytest

from selseg.data.errors import DatasetError
from selseg.data.formats import labelled_dataset
from selseg.data.frame_list import only_frames, read_frame_list
from tests.official_layouts import write_idd

# frame ids repeat across sequences, as in IDD's release: "frame0005" is in sequences 0 and 17
SEQUENCES = {"0": ["frame0005", "frame0010"], "17": ["frame0005"], "203": ["021987", "021990"]}


@pytest.fixture
def idd(tmp_path):
    root, _ = write_idd(tmp_path / "idd", SEQUENCES)
    return labelled_dataset("idd_lite", root, "train")


def names(ds):
    return [ds.name_of(p) for p in ds.pairs]


def test_a_queue_csv_selects_its_frames_by_path_tail_in_split_order(tmp_path, idd):
    queue = tmp_path / "queue.csv"
    queue.write_text("rank,frame,rule,value,mean_score\n1,203/021990_image.jpg,random,,0.5\n"
                     "2,0/frame0005_image.jpg,random,,0.4\n")
    chosen = only_frames(idd, read_frame_list(queue), queue)
    assert names(chosen) == ["0_frame0005", "203_021990"]
    assert len(idd) == 5  # the split itself is left whole


def test_entries_by_frame_name_json_queue_and_text(tmp_path, idd):
    (tmp_path / "q.json").write_text(json.dumps({"queue": [{"rank": 1, "frame": "17_frame0005.png"}]}))
    (tmp_path / "list.txt").write_text("# labelled on monday\n0_frame0010\n\n leftImg8bit/train/203/021987_image.jpg\n")
    (tmp_path / "plain.json").write_text(json.dumps(["203_021990"]))
    assert names(only_frames(idd, read_frame_list(tmp_path / "q.json"), "q")) == ["17_frame0005"]
    assert names(only_frames(idd, read_frame_list(tmp_path / "list.txt"), "l")) == ["0_frame0010", "203_021987"]
    assert names(only_frames(idd, read_frame_list(tmp_path / "plain.json"), "p")) == ["203_021990"]


@pytest.mark.parametrize("entries, message", [
    (["0/frame0099_image.jpg"], "is not a frame of"),
    (["frame0005_image.jpg"], "names 2 frames"),  # the id alone is in two sequences
    (["0/frame0005_image.jpg", "0_frame0005"], "name the same frame"),
])
def test_entries_that_name_no_frame_several_or_one_twice_are_refused(idd, entries, message):
    with pytest.raises(DatasetError, match=message) as err:
        only_frames(idd, entries, "queue.csv")
    assert str(err.value).startswith("queue.csv: ")


@pytest.mark.parametrize("name, text, message", [
    ("q.csv", "rank,name\n1,a\n", "needs a 'frame' column"),
    ("q.json", "{\"rows\": []}", "a labelling queue"),
    ("q.json", "[1, 2]", "every entry must be a frame name"),
    ("q.json", "{not json", "not valid JSON"),
    ("l.txt", "# only a comment\n", "no frames listed"),
])
def test_malformed_lists_are_refused_naming_the_file(tmp_path, name, text, message):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(DatasetError, match=message) as err:
        read_frame_list(path)
    assert str(path) in str(err.value)
    with pytest.raises(DatasetError, match="frame list not found"):
        read_frame_list(tmp_path / "absent.csv")
