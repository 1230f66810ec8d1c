"""Depth, mask and error pictures, and the labelled grid."""

import numpy as np
import pytest
import torch

from asanet.eval.pictures import CAPTION_HEIGHT, depth_picture, error_picture, grid, image_picture, mask_picture


def test_depth_picture_is_bright_near_and_black_without_depth():
    depth = np.array([[1.0, 10.0, 0.0]])
    picture = depth_picture(depth)
    assert picture.shape == (1, 3, 3) and picture.dtype == np.uint8
    assert picture[0, 0].sum() > picture[0, 1].sum()  # near is bright (magma)
    assert (picture[0, 2] == 0).all()  # no depth: black
    assert depth_picture(torch.full((1, 1, 2, 2), 5.0)).shape == (2, 2, 3)


def test_mask_error_and_image_pictures():
    assert (mask_picture(np.array([[0, 3]]))[0, :, 0] == [0, 255]).all()
    error = error_picture(np.array([[0.0, 1.0, 5.0]]), vmax=1.0)
    assert (error[0, 1] == error[0, 2]).all()  # clipped at vmax
    image = image_picture(torch.ones(3, 2, 4))
    assert image.shape == (2, 4, 3) and (image == 255).all()
    with pytest.raises(ValueError, match="single"):
        depth_picture(np.ones((2, 2, 2)))


def test_grid_lays_out_rows_with_captions():
    tile = np.zeros((4, 5, 3), np.uint8)
    canvas = grid([[(tile, "a"), (tile, "b")], [(tile, "c")]], scale=2)
    assert canvas.shape == (2 * (8 + CAPTION_HEIGHT), 20, 3)
    assert (canvas[2 * CAPTION_HEIGHT + 8:, 10:] == 255).all()  # the short row's missing tile stays white
    with pytest.raises(ValueError, match="picture 'b'"):
        grid([[(tile, "a"), (np.zeros((3, 5, 3), np.uint8), "b")]])
