"""`gridrt render | info`: the command line."""
from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys

from . import variants


def grid_arg(text: str):
    """argparse type of a grid spec on the command line: 'auto' (any case), N or NX,NY,NZ (also
    NXxNYxNZ), as the API takes it."""
    if text.strip().lower() == "auto":
        return "auto"
    parts = text.lower().replace("x", ",").split(",")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"grid must be 'auto', N or NX,NY,NZ, got {text!r}") from None
    if len(vals) not in (1, 3) or min(vals) < 1:
        raise argparse.ArgumentTypeError(f"grid must be 'auto', N or NX,NY,NZ with positive sizes, got {text!r}")
    return vals[0] if len(vals) == 1 else tuple(vals)


def int_at_least(low: int):
    """argparse type: an integer >= ``low``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < low:
            what = "a positive integer" if low == 1 else f"an integer >= {low}"
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v
    parse.__name__ = f"integer >= {low}"  # argparse names the type in some messages
    return parse


positive_int = int_at_least(1)


def _budget_arg(text: str) -> str:
    from .memory import MemoryBudgetError, parse_bytes
    try:
        parse_bytes(text)
    except MemoryBudgetError:
        raise argparse.ArgumentTypeError(f"expected bytes or a number with K, M, G or T, got {text!r}") from None
    return text


class Interrupted(BaseException):
    """Ctrl-C or SIGTERM, raised where the program is, so that ``finally`` blocks (temporary
    files) run; ``status`` is the shell's 128 + signal number. A BaseException, as
    KeyboardInterrupt: ``except Exception`` (a sweep going on past one failure) lets it through."""

    def __init__(self, signum: int):
        self.status = 128 + signum
        super().__init__(f"interrupted ({signal.Signals(signum).name})")


@contextlib.contextmanager
def interrupts_as_exceptions():
    """Inside the block SIGINT and SIGTERM raise ``Interrupted`` (outside the main thread, or
    where signals cannot be set, nothing changes)."""
    def raise_it(signum, frame):
        raise Interrupted(signum)
    try:
        old = {s: signal.signal(s, raise_it) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: the message and where to find the usage, exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog="gridrt", description="Uniform-grid Whitted ray tracer (Cioli et al. 2011) in Dr.Jit")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a scene file to PNG or JPEG (sRGB), EXR, HDR or TIFF (linear)")
    r.add_argument("scene", help="scene file (.toml)")
    r.add_argument("-o", "--output", required=True, help="output image (.png, .jpg: 8-bit sRGB; .exr, .hdr, "
                   ".tif: linear float)")
    r.add_argument("--variant", default="gpu-ii", choices=variants.NAMES)
    r.add_argument("--backend", choices=("cuda", "llvm"))
    r.add_argument("--grid", type=grid_arg, help="'auto', N or NX,NY,NZ (default: the scene's)")
    r.add_argument("--spp", type=positive_int, help="n: n x n samples per pixel (default: the scene's)")
    r.add_argument("--max-depth", type=int_at_least(0), help="bounces after the primary hit (default: the scene's)")
    r.add_argument("--width", type=positive_int)
    r.add_argument("--height", type=positive_int)
    r.add_argument("--frames", type=positive_int, default=1, help="render this many frames and report the median")
    r.add_argument("--memory-budget", type=_budget_arg, metavar="BYTES",
                   help="most memory the frame may plan to use, e.g. 16G (default: 80%% of the memory available)")
    i = sub.add_parser("info", help="print a scene's row of the paper's Tables II-IV and its grid's stats")
    i.add_argument("scenes", nargs="+", help="scene files (.toml)")
    i.add_argument("--grid", type=grid_arg, help="grid spec (default: the scene's)")
    return p


def _render(args) -> int:
    import numpy as np

    from .image import image_format, write_image
    from .memory import budget_set
    from .render import Renderer
    from .sceneio import load_scene

    # Fail before rendering, not after, when the image cannot be written.
    image_format(args.output)
    overrides = {k: getattr(args, k) for k in ("width", "height", "max_depth") if getattr(args, k) is not None}
    scene = load_scene(args.scene, **overrides)
    out_dir = os.path.dirname(os.path.abspath(args.output))
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError as e:
        raise OSError(f"cannot write {args.output!r}: {e.strerror} ({e.filename})") from None
    if not os.access(out_dir, os.W_OK):
        raise OSError(f"cannot write {args.output!r}: directory {out_dir!r} is not writable")
    with budget_set(args.memory_budget):
        r = Renderer(scene, args.variant, backend=args.backend, grid=args.grid, spp=args.spp)
    walls, kernels = [], []
    for _ in range(args.frames):
        img = r.render()
        walls.append(r.stats["frame_seconds"])
        kernels.append(r.stats["kernel_seconds"])
    write_image(args.output, img)
    g = r.grid.stats
    wall, kern = float(np.median(walls)), float(np.median(kernels))
    print(f"{scene.name}: {scene.camera.width}x{scene.camera.height} {args.variant} on {r.backend}, grid "
          f"{'x'.join(map(str, g.resolution))} built in {g.build_seconds:.3f} s; frame {wall * 1e3:.1f} ms "
          f"({1.0 / wall:.1f} fps), kernels {kern * 1e3:.1f} ms -> {args.output}")
    return 0


def _info(args) -> int:
    from .grid import build_grid
    from .sceneio import load_scene

    head = f"{'scene':<24} {'objects':>7} {'lights':>6} {'triangles':>10} {'degenerate':>10}  {'grid':<12} {'refs':>9} {'empty':>6} {'mean':>6} {'max':>5} {'MiB':>7} {'build s':>7}"
    for k, path in enumerate(args.scenes):
        s = load_scene(path)
        g = build_grid(s.vertices, s.faces, s.grid if args.grid is None else args.grid).stats
        if k == 0:  # not before the first scene loads: an error alone is one line
            print(head)
        print(f"{s.name:<24} {s.num_objects:>7} {s.num_lights:>6} {s.num_triangles:>10,} {s.degenerate_faces:>10}  "
              f"{'x'.join(map(str, g.resolution)):<12} {g.references:>9,} {g.empty_fraction:>6.1%} "
              f"{g.mean_per_nonempty:>6.1f} {g.max_per_cell:>5} {g.bytes / 2**20:>7.2f} {g.build_seconds:>7.3f}")
    return 0


def main(argv=None) -> int:
    from .backend import BackendError
    from .grid import GridError
    from .scene import SceneError

    try:
        args = _parser().parse_args(argv)
    except SystemExit as e:  # --help (0), or a usage error already printed on one line (2)
        return e.code if isinstance(e.code, int) else 2
    try:
        with interrupts_as_exceptions():
            return _render(args) if args.command == "render" else _info(args)
    except (Interrupted, KeyboardInterrupt) as e:  # KeyboardInterrupt: where no handler could be set
        e = e if isinstance(e, Interrupted) else Interrupted(signal.SIGINT)
        print(f"gridrt {args.command}: {e}", file=sys.stderr)
        return e.status
    except (SceneError, GridError, BackendError, ValueError, OSError) as e:
        print(f"gridrt {args.command}: error: {e}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"gridrt {args.command}: error: out of memory; lower the resolution, spp or grid size", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
