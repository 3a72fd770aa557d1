"""``harness backends``: images saved on one backend, compared with the same rendered on another."""
import argparse
import json

import numpy as np

from harness import backends
from harness.scenes import scene_paths


def _fake_cuda_run(tmp_path, images):
    """An images.npz as ``backends save`` writes it on the GPU machine (here: LLVM renders)."""
    meta = {"backend": "cuda", "device": "a test", "width": 48}
    np.savez_compressed(tmp_path / "images.npz", __meta__=np.array(json.dumps(meta)), **images)


def test_compare_passes_identical_images_and_catches_a_wrong_one(tmp_path, capsys):
    paths = scene_paths(["Pri_I"])
    images = backends.render_all(paths, ["gpu-ii"], "llvm", 48, log=lambda *_: None)
    assert list(images) == ["Pri_I/gpu-ii"] and images["Pri_I/gpu-ii"].shape == (36, 48, 3)
    _fake_cuda_run(tmp_path, images)
    args = argparse.Namespace(dir=str(tmp_path), backend="llvm", out=str(tmp_path / "table.md"))
    assert backends.compare(args) == 0
    table = (tmp_path / "table.md").read_text()
    assert "| Pri_I | gpu-ii | 1.000000 |" in table and "1/1 pairs agree" in table

    wrong = images["Pri_I/gpu-ii"].copy()
    wrong[:12, :12] += 0.2                       # a block of pixels clearly off
    _fake_cuda_run(tmp_path, {"Pri_I/gpu-ii": wrong})
    assert backends.compare(args) == 1
    assert "DIFFER" in (tmp_path / "table.md").read_text()
