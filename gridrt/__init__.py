"""gridrt: a uniform-grid Whitted ray tracer in Dr.Jit, in the variants of Cioli et al. (2011)."""
from . import backend as _backend  # noqa: F401  (sets DRJIT_LIBLLVM_PATH before drjit loads)
from .backend import BackendError
from .scene import Camera, Light, Material, Scene, SceneError

__all__ = ["BackendError", "Camera", "Light", "Material", "Scene", "SceneError"]
from .query import HitQuery, Hits, intersect
from .render import Renderer
from .sceneio import load_scene, read_mesh, read_mtl, read_obj
from . import structures, trimesh, variants

__all__ += ["HitQuery", "Hits", "intersect", "load_scene", "read_mesh", "read_mtl", "read_obj", "Renderer", "structures",
            "trimesh", "variants"]
