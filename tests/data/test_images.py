"""asanet.data.images readers: decoded content, and errors that name the file."""

import cv2
import numpy as np
import pytest

from asanet.data.images import read_depth_png, read_image, read_mask_png


def test_readers_decode_what_was_written(tmp_path):
    bgr = np.zeros((4, 5, 3), np.uint8)
    bgr[..., 2] = 200  # red in OpenCV's BGR order
    cv2.imwrite(str(tmp_path / "image.png"), bgr)
    cv2.imwrite(str(tmp_path / "depth.png"), np.full((4, 5), 512, np.uint16))
    cv2.imwrite(str(tmp_path / "mask.png"), np.eye(4, 5, dtype=np.uint8) * 255)
    assert read_image(tmp_path / "image.png")[0, 0].tolist() == [200, 0, 0]
    np.testing.assert_array_equal(read_depth_png(tmp_path / "depth.png"), np.full((4, 5), 2.0, np.float32))
    np.testing.assert_array_equal(read_mask_png(tmp_path / "mask.png"), np.eye(4, 5, dtype=bool))


@pytest.mark.parametrize(
    "reader, what", [(read_image, "image"), (read_depth_png, "depth image"), (read_mask_png, "mask image")]
)
def test_missing_and_undecodable_files_are_named(tmp_path, reader, what):
    with pytest.raises(FileNotFoundError, match=f"{what} not found: .*absent.png"):
        reader(tmp_path / "absent.png")
    (tmp_path / "broken.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match=f"could not decode {what} .*broken.png"):
        reader(tmp_path / "broken.png")


def test_depth_must_be_uint16_and_mask_single_channel(tmp_path):
    cv2.imwrite(str(tmp_path / "depth8.png"), np.zeros((2, 2), np.uint8))
    cv2.imwrite(str(tmp_path / "mask3.png"), np.zeros((2, 2, 3), np.uint8))
    with pytest.raises(ValueError, match="single-channel uint16 PNG"):
        read_depth_png(tmp_path / "depth8.png")
    with pytest.raises(ValueError, match="must be single-channel"):
        read_mask_png(tmp_path / "mask3.png")
