"""Categories from the folder layout (ACRONYM's meshes/<Category>/<file>)."""

from pathlib import Path

import pytest

from da2_tasks.objects.layout import category_from_layout

ROOT = Path("/data/acronym")


@pytest.mark.parametrize(
    ("relative", "expected"),
    [
        ("meshes/Mug/10f6e09036350e92b3f21f1137c3c347.obj", "Mug"),  # root above meshes/
        ("Chair/abc.obj", "Chair"),  # root is the meshes folder
        ("abc.obj", None),  # no folder: nothing to say
        ("models/abc.obj", None),  # ShapeNetSem's generic folder
        ("meshes/abc.obj", None),
        ("02691156/1a04e3eab45ca15dd86060f189eb133/models/model_normalized.obj", None),
        (".hidden/abc.obj", None),
    ],
)
def test_category_from_layout(relative, expected):
    assert category_from_layout(ROOT, ROOT / relative) == expected


def test_outside_root_gives_none():
    assert category_from_layout(ROOT, Path("/elsewhere/Mug/a.obj")) is None


def test_layout_root_is_relative_to_the_given_folder(tmp_path):
    """The same file read through its meshes folder or the folder above gives one category."""
    file = tmp_path / "meshes" / "Table" / "t.stl"
    file.parent.mkdir(parents=True)
    file.write_bytes(b"")
    assert category_from_layout(tmp_path, file) == "Table"
    assert category_from_layout(tmp_path / "meshes", file) == "Table"
