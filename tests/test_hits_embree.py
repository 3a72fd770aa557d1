"""gridrt's hits on the Stanford Bunny against Embree's (robust mode), for each intersector.

512 x 512 primary rays of scenes' Bunny camera, and 100k random rays around it (inside and
outside its box, axis-parallel and signed-zero directions). Required: hit/miss agreement of at
least 99.99% of rays, and the same triangle on at least 99.9% of the rays both hit.
"""
from __future__ import annotations

import numpy as np
import pytest

import gridrt
from gridrt.intersectors import NAMES as INTERSECTORS
from harness.hits import hit_agreement
from harness.rays import primary_rays, random_rays
from harness.scenes import find_scene

pytestmark = pytest.mark.slow



@pytest.fixture(scope="module")
def bunny():
    from gridrt.sceneio import load_scene
    scene = load_scene(find_scene("bunny"))
    from harness.embree_ref import EmbreeReference

    embree = EmbreeReference(scene)
    rays = {"primary 512x512": primary_rays(scene.camera, width=512),
            "random 100k": random_rays(scene, 100_000, seed=2011)}
    assert len(rays["primary 512x512"][0]) == 512 * round(512 * scene.camera.height / scene.camera.width)
    refs = {name: embree.intersect(o, d) for name, (o, d) in rays.items()}
    return scene, rays, refs


@pytest.mark.parametrize("structure", gridrt.structures.NAMES)
@pytest.mark.parametrize("intersector", INTERSECTORS)
def test_bunny_hits_agree_with_embree(bunny, intersector, structure):
    scene, rays, refs = bunny
    # One call for both ray sets: the structure is built once.
    o = np.concatenate([r[0] for r in rays.values()])
    d = np.concatenate([r[1] for r in rays.values()])
    h = gridrt.intersect(scene, o, d, intersector=intersector, structure=structure,
                         grid=gridrt.structures.get(structure).scene_spec(scene.grid))
    start = 0
    for name, (o, d) in rays.items():
        ref = refs[name]
        part = slice(start, start + len(o))
        start += len(o)
        assert 0.05 < ref.hit.mean() < 0.95, f"{name}: the rays should both hit and miss the Bunny"
        a = hit_agreement({"hit": h.hit[part], "t": h.t[part], "tri": h.tri[part]}, ref)
        assert a["hit_agree"] >= 0.9999, f"{intersector}, {structure}, {name}: hit/miss agreement {a}"
        assert a["tri_agree"] >= 0.999, f"{intersector}, {structure}, {name}: triangle agreement {a}"
        assert a["dt_median"] < 1e-6, f"{intersector}, {structure}, {name}: distances {a}"


def test_hit_agreement_counts():
    a = {"hit": np.array([True, True, False, True, False]), "t": np.array([1.0, 2.0, np.inf, 4.0, np.inf]),
         "tri": np.array([0, 1, -1, 3, -1])}
    b = {"hit": np.array([True, True, True, True, False]), "t": np.array([1.0, 2.2, 5.0, 4.0, np.inf]),
         "tri": np.array([0, 1, 2, 7, -1])}
    r = hit_agreement(a, b)
    assert r["rays"] == 5 and r["hit_agree"] == 0.8 and r["only_a"] == 0 and r["only_b"] == 1
    assert r["common"] == 3 and r["tri_differ"] == 1 and r["tri_agree"] == pytest.approx(2 / 3)
    assert r["dt_max"] == pytest.approx(0.2 / 2.2) and r["dt_median"] == pytest.approx(0.1 / 2.2)
    r = hit_agreement(a, b, exclude=np.array([False, False, True, True, False]))
    assert r["rays"] == 3 and r["hit_agree"] == 1.0 and r["tri_agree"] == 1.0
