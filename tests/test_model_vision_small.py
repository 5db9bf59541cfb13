"""The small CPU vision encoder's coordinate channels (``model.vision_encoder.coord_channels``).

Average pooling a feature map into a few tokens keeps what is in a token's region, not where in it: CoordConv
appends each pixel's normalised (u, v) so the CNN can write position into its features. Off, the encoder is the
one every earlier checkpoint holds (same parameter names and shapes).
"""

from __future__ import annotations

import torch

from lad_drive.models.vision import build_vision_encoder
from tests.test_model_support import tiny_cfg


def _encoder(coord: bool):
    torch.manual_seed(0)
    return build_vision_encoder(tiny_cfg([f"model.vision_encoder.coord_channels={str(coord).lower()}"]).vision_encoder)


def _frames(n: int = 2, image: int = 32, points: int = 64):
    g = torch.Generator().manual_seed(0)
    feats = {f"rgb_{v}": torch.rand(n, 3, image, image, generator=g) for v in ("front", "left", "right", "rear", "center")}
    feats.update(lidar=torch.randn(n, points, 4, generator=g) * 10, lidar_num_points=torch.full((n,), points),
                 speed=torch.rand(n, generator=g))
    return feats


def test_coordinate_channels_are_the_normalised_pixel_grid():
    maps = torch.zeros(2, 3, 4, 5)
    out = _encoder(True)._with_coords(maps)
    assert out.shape == (2, 5, 4, 5)
    assert torch.equal(out[:, :3], maps)
    assert torch.allclose(out[0, 3, 0], torch.linspace(-1, 1, 5))  # u: left to right
    assert torch.allclose(out[0, 4, :, 0], torch.linspace(-1, 1, 4))  # v: top to bottom
    assert _encoder(False)._with_coords(maps) is maps


def test_coordinate_channels_widen_only_the_first_convolutions_and_keep_the_tokens():
    plain, coord = _encoder(False), _encoder(True)
    assert plain.camera_cnn[0].in_channels == 3 and coord.camera_cnn[0].in_channels == 5
    assert coord.lidar_cnn[0].in_channels == plain.lidar_cnn[0].in_channels + 2
    assert plain.state_dict().keys() == coord.state_dict().keys()
    tokens = coord(_frames())
    assert tokens.shape == plain(_frames()).shape == (2, coord.num_tokens, coord.embed_dim)


def test_only_with_coordinates_does_the_camera_cnn_know_where_it_looks():
    """A blank image: without coordinates every interior cell of the CNN's map is the same feature (the CNN is
    translation-invariant away from the zero padding), so pooling cannot tell regions apart by content alone;
    with them the features vary with position."""
    blank = torch.zeros(1, 3, 128, 128)
    for coord, varies in ((False, False), (True, True)):
        encoder = _encoder(coord)
        with torch.no_grad():
            interior = encoder.camera_cnn(encoder._with_coords(blank))[0, :, 2:6, 2:6]  # an 8 x 8 map
        spread = (interior - interior[:, :1, :1]).abs().max()
        assert bool(spread > 1e-4) is varies
