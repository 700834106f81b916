"""In a notebook: a rendered picture that draws itself, and a Forest that says what it holds."""

import io

import numpy as np
import pytest
from PIL import Image

import forestcl
from forestcl import Forest, Scene, Terrain


def test_show_gives_the_picture_as_a_notebook_draws_it(renderer):
    image = renderer.render(Scene(Forest.generate(2, seed=4, iterations=60), width=64, height=40))
    assert isinstance(image, np.ndarray) and image.dtype == np.uint8      # render is unchanged
    png = forestcl.show(image)._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(png))), image)


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4, 3), np.float32)])
def test_show_names_what_it_takes(bad):
    with pytest.raises(ValueError, match=r"image must be a uint8 array of shape \(height, width, 3\)"):
        forestcl.show(bad)


def test_a_forests_repr_says_what_it_holds():
    bounds = ((-30.0, -30.0), (30.0, 30.0))
    plain = repr(Forest.generate(3, bounds=bounds, seed=1, iterations=20))
    assert plain.startswith("Forest(n_trees=3, species={ordinary: 3}, steps=20, ")
    assert "prototypes" not in plain and "terrain" not in plain and "surround" not in plain
    forest = Forest.generate(6, bounds=bounds, seed=1, iterations=20, preset="birch:0.5,oak:0.5",
                             prototypes=2, terrain=Terrain("hills", bounds=bounds), ground_cover=0.5,
                             surround="forest")
    counts = np.bincount(forest.species_of_tree, minlength=2)
    text = repr(forest)
    assert f"species={{birch: {counts[0]}, oak: {counts[1]}}}" in text
    for held in ("n_trees=6", "prototypes=2", "terrain='hills'", "ground_cover=0.5",
                 f"surround='forest' ({len(forest.surround.positions):,} trees round it)"):
        assert held in text, held
