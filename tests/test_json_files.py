"""`read_json_object`: every way a small JSON file can be wrong gives the caller's error, naming the file."""

import pytest

from futureduet.data.errors import DataError
from futureduet.json_files import read_json_object, write_json_atomic


class MyError(ValueError):
    pass


def test_reads_an_object(tmp_path):
    f = tmp_path / "a.json"
    f.write_text('{"x": [1, 2], "y": null}')
    assert read_json_object(f) == {"x": [1, 2], "y": None}


@pytest.mark.parametrize("content, problem", [
    (b"{bad", "is not valid JSON"),
    (b"", "is not valid JSON"),
    (b"\xff\xfe{}", "is not valid JSON"),  # not UTF-8
    (b"[1, 2]", "is not a JSON object (got list)"),
    (b'"text"', "is not a JSON object (got str)"),
])
def test_bad_content_raises_the_callers_error_naming_the_file(tmp_path, content, problem):
    f = tmp_path / "a.json"
    f.write_bytes(content)
    with pytest.raises(MyError) as e:
        read_json_object(f, MyError)
    assert str(e.value).startswith(f"{f} {problem}")


def test_missing_file_and_a_factory_that_adds_context(tmp_path):
    f = tmp_path / "gone.json"
    with pytest.raises(DataError) as e:
        read_json_object(f, lambda m: DataError(m, file=f), what="cache.json")
    assert e.value.reason == "cache.json is missing" and e.value.file == str(f)


def test_atomic_write_replaces_the_file_whole_and_leaves_no_temp(tmp_path):
    f = tmp_path / "sub" / "a.json"
    write_json_atomic(f, {"b": 1, "a": [1, 2]}, indent=2, sort_keys=True)
    assert f.read_text() == '{\n  "a": [\n    1,\n    2\n  ],\n  "b": 1\n}\n'
    write_json_atomic(f, {"c": None})
    assert read_json_object(f) == {"c": None} and [p.name for p in f.parent.iterdir()] == ["a.json"]
