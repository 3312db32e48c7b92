"""Image headers read without decoding (frames.image_info), and the pixel limit of decode_rgb / decode_depth."""

import io
import re

import cv2
import numpy as np
import pytest

from pharmapick.bench.serve import zero_png
from pharmapick.deploy.frames import (
    ImageTooLarge,
    decode_depth,
    decode_rgb,
    encode_depth_png,
    image_info,
    image_size,
)


def _npy(a: np.ndarray) -> bytes:
    b = io.BytesIO()
    np.save(b, a)
    return b.getvalue()


def _encode(ext: str, img: np.ndarray, *params: int) -> bytes:
    ok, buf = cv2.imencode(ext, img, list(params))
    assert ok
    return buf.tobytes()


def test_sizes_from_png_jpeg_and_npy_headers():
    img = np.zeros((37, 53, 3), np.uint8)
    assert image_size(_encode(".png", img)) == (53, 37)
    assert image_info(_encode(".png", img))[1:] == (53, 37, 8, 3)
    assert image_info(_encode(".png", np.zeros((5, 7), np.uint16)))[1:] == (7, 5, 16, 1)
    assert image_info(_encode(".png", np.zeros((5, 7, 4), np.uint8))).channels == 4
    assert image_info(_encode(".jpg", img)) == ("jpeg", 53, 37, 8, 3)
    progressive = _encode(".jpg", img, cv2.IMWRITE_JPEG_PROGRESSIVE, 1)
    assert image_size(progressive) == (53, 37)
    assert image_info(_npy(np.zeros((37, 53), np.float32))) == ("npy", 53, 37, 32, 1)
    assert image_info(_npy(np.zeros((37, 53, 3), np.uint8))) == ("npy", 53, 37, 8, 3)
    v2 = io.BytesIO()
    np.lib.format.write_array(v2, np.zeros((3, 4, 3), np.uint8), version=(2, 0))
    assert image_size(v2.getvalue()) == (4, 3)


def test_a_bomb_is_sized_from_its_header_and_refused_undecoded():
    bomb = zero_png(20_000, 20_000)
    assert len(bomb) < 500_000 and image_info(bomb) == ("png", 20_000, 20_000, 8, 1)
    assert image_info(zero_png(20_000, 20_000, 16)).bits == 16
    with pytest.raises(ImageTooLarge, match=r"^rgb is 20000 x 20000 = 400000000 pixels, over the limit of 1048576$"):
        decode_rgb(bomb, "rgb", max_pixels=2**20)
    with pytest.raises(ImageTooLarge, match="depth is 20000 x 20000"):
        decode_depth(zero_png(20_000, 20_000, 16), max_pixels=2**20)
    small = zero_png(64, 48, 16)  # the generator's PNGs decode
    assert decode_depth(small, max_pixels=64 * 48).shape == (48, 64)
    assert decode_rgb(zero_png(64, 48), max_pixels=64 * 48).shape == (48, 64, 3)


@pytest.mark.parametrize(
    "data, message",
    [
        (b"GIF89a" + bytes(20), "no PNG, JPEG or .npy signature"),
        (b"\x89PNG\r\n\x1a\n" + bytes(40), "without its IHDR"),
        (zero_png(8, 8)[:20], "without its IHDR"),
        (zero_png(8, 8)[:16] + bytes(17), "malformed IHDR"),
        (b"\xff\xd8\xff\xe0\x00\x10" + bytes(14) + b"\xff\xda\x00\x02", "without a frame header"),
        (b"\xff\xd8\xff\xc0\x00\x11\x08\x00\x00\x00\x10\x03" + bytes(12), "0 pixels"),
        (b"\xff\xd8\x00\x01\x02\x03", "malformed segment"),
        (b"\xff\xd8", "without a frame header"),
        (_npy(np.zeros((4, 4), np.float32))[:-1], "bytes of data"),
        (_npy(np.zeros(4, np.float32)), "must be [H, W]"),
        (_npy(np.zeros((4, 4), np.float32))[:10], "unreadable header"),
        (b"\x93NUMPY\x03\x00" + bytes(20), "unreadable header"),
    ],
)
def test_unreadable_headers_are_one_line(data, message):
    with pytest.raises(ValueError, match=re.escape(message)) as err:
        image_info(data)
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="rgb: not a PNG/JPEG image nor a .npy array") as err:
        decode_rgb(data, max_pixels=10**6)
    assert "\n" not in str(err.value)


def test_decoders_refuse_the_wrong_kind_from_the_header():
    with pytest.raises(ValueError, match="16-bit PNG; rgb must be 8-bit colour"):
        decode_rgb(_encode(".png", np.zeros((4, 4, 3), np.uint16)))
    with pytest.raises(ValueError, match="16-bit single-channel, got a 8-bit PNG of 4 channel"):
        decode_depth(_encode(".png", np.zeros((4, 4, 4), np.uint8)))
    with pytest.raises(ValueError, match="16-bit single-channel, got a 8-bit JPEG"):
        decode_depth(_encode(".jpg", np.zeros((4, 4, 3), np.uint8)))
    with pytest.raises(ValueError, match="do not decode"):
        decode_rgb(zero_png(64, 64)[:60])
    depth = np.full((6, 5), 0.5, np.float32)
    np.testing.assert_allclose(decode_depth(encode_depth_png(depth), max_pixels=30), depth)
    with pytest.raises(ImageTooLarge, match="over the limit of 29"):
        decode_depth(encode_depth_png(depth), max_pixels=29)
    with pytest.raises(ImageTooLarge, match="rgb is 5 x 6"):
        decode_rgb(_npy(np.zeros((6, 5, 3), np.uint8)), max_pixels=29)
