"""clothflat.jsonfiles: reads whose errors name the file (and the line), gzip-compressed JSON read alike,
atomic writes."""

import gzip

import pytest

from clothflat.jsonfiles import read_json, read_jsonl, write_json


def test_round_trip_and_errors_name_the_file(tmp_path):
    path = tmp_path / "a.json"
    write_json(path, {"b": [1, 2], "a": None})
    assert read_json(path) == {"a": None, "b": [1, 2]} and not (tmp_path / "a.json.tmp").exists()
    path.write_text('{"a": ')
    with pytest.raises(ValueError, match=rf"{path} is not valid JSON"):
        read_json(path)
    path.write_bytes(b"\xff\xfe")
    with pytest.raises(ValueError, match=rf"{path} is not valid JSON"):
        read_json(path)
    path.write_text('{"steps": 3, "policy": {"deter": 8}, "steps": 5}')  # json alone keeps steps 5 silently
    with pytest.raises(ValueError, match=rf"{path} is not valid JSON: key 'steps' given twice"):
        read_json(path)
    path.write_text('{"a": {"b": 1}, "c": {"b": 2}}')  # the same key in two objects is no duplicate
    assert read_json(path) == {"a": {"b": 1}, "c": {"b": 2}}
    with pytest.raises(FileNotFoundError, match=rf"{tmp_path / 'none.json'} is missing"):
        read_json(tmp_path / "none.json")
    with pytest.raises(IsADirectoryError, match="is a folder, not a file"):
        read_json(tmp_path)


def test_gzip_compressed_json_is_read_and_a_damaged_one_named(tmp_path):
    path = tmp_path / "a.json.gz"
    path.write_bytes(gzip.compress(b'{"a": [1, 2]}'))
    assert read_json(path) == {"a": [1, 2]}
    for damaged in (gzip.compress(b'{"a": [1, 2]}')[:-6], b"not gzip", gzip.compress(b'{"a": ')):
        path.write_bytes(damaged)
        with pytest.raises(ValueError, match=rf"{path} is not valid JSON"):
            read_json(path)


def test_json_lines_skip_blank_lines_and_name_a_bad_one(tmp_path):
    path = tmp_path / "e.jsonl"
    path.write_text('{"i": 0}\n\n{"i": 1}\n')
    assert read_jsonl(path) == [{"i": 0}, {"i": 1}]
    path.write_text('{"i": 0}\n{"i": \n')
    with pytest.raises(ValueError, match=rf"{path}, line 2, is not valid JSON"):
        read_jsonl(path)
