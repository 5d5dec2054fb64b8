"""Image decoding without the decoders' own stderr lines, strict YAML, CSV headers (bad-input rules)."""

import os

import cv2
import numpy as np
import pytest

from rigtools.errors import InputError
from rigtools.io import decode_image, load_yaml, read_image
from rigtools.logs import read_joint_table
from rigtools.rig import load_rig


@pytest.fixture()
def images(tmp_path):
    img = (np.arange(64 * 48) % 251).astype(np.uint8).reshape(48, 64)
    for ext in ("png", "jpg"):
        cv2.imwrite(str(tmp_path / f"ok.{ext}"), img)
        data = (tmp_path / f"ok.{ext}").read_bytes()
        (tmp_path / f"half.{ext}").write_bytes(data[: len(data) // 2])
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "text.png").write_text("not an image")
    return tmp_path, img


def test_a_good_image_decodes_and_a_broken_one_is_one_error_naming_the_file(images, capfd):
    folder, img = images
    assert np.array_equal(read_image(folder / "ok.png", cv2.IMREAD_GRAYSCALE), img)
    assert read_image(folder / "ok.jpg", cv2.IMREAD_GRAYSCALE).shape == img.shape
    for name in ("half.png", "half.jpg", "empty.png", "text.png", "missing.png"):
        with pytest.raises(InputError) as exc:
            read_image(folder / name, cv2.IMREAD_GRAYSCALE)
        assert str(exc.value).startswith(str(folder / name)) and "cannot read the image" in str(exc.value)
        assert "\n" not in str(exc.value)
    # libpng's own "libpng error: ..." went into the message, not onto the process's stderr
    out, err = capfd.readouterr()
    assert "libpng" not in err and "JPEG" not in err
    img, said = decode_image((folder / "half.png").read_bytes(), cv2.IMREAD_GRAYSCALE)
    assert img is None and "incomplete" in said and "WARN" not in said      # OpenCV's log prefix dropped
    os.write(2, b"still here\n")                                           # fd 2 is the process's again
    assert "still here" in capfd.readouterr().err


def test_yaml_with_a_key_twice_is_refused_with_its_line(tmp_path):
    assert load_yaml("a: 1\nb: {c: 2, d: [1, 2]}\n") == {"a": 1, "b": {"c": 2, "d": [1, 2]}}
    text = open("examples/franka_rig.yaml").read().replace("    width: 640\n", "    width: 640\n    width: 1280\n", 1)
    (tmp_path / "rig.yaml").write_text(text)
    with pytest.raises(InputError, match=r"rig.yaml: invalid YAML at line \d+: found the key 'width' twice"):
        load_rig(tmp_path / "rig.yaml")
    import yaml
    with pytest.raises(yaml.YAMLError, match="unhashable"):                # a list as a key: YAML's error,
        load_yaml("? [1, 2]\n: 3\n")                                      # not a TypeError


def test_csv_header_naming_a_column_twice_is_refused_and_a_byte_order_mark_is_skipped(tmp_path):
    rows = "t,q1,q2\n0.0,0.1,0.2\n1.0,0.3,0.4\n"
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + rows.encode())
    table = read_joint_table(tmp_path / "bom.csv", joint_names=["q1", "q2"])
    assert table.q.tolist() == [[0.1, 0.2], [0.3, 0.4]]
    (tmp_path / "dup.csv").write_text("q1,t,q1,q2\n0.5,0.0,0.1,0.2\n")
    with pytest.raises(InputError, match=r"dup.csv: the header names column q1 twice \(fields 1, 3\)"):
        read_joint_table(tmp_path / "dup.csv", joint_names=["q1", "q2"])
