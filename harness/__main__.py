"""`python -m harness COMMAND ...`: each command lives in the harness module of its name."""
import importlib
import signal
import sys

COMMANDS = {
    "hits": "harness.hits",            # gridrt hits against Embree and the brute force
    "validate": "harness.validate",    # images against Mitsuba's whitted integrator
    "defects": "harness.defects",      # defects injected into gridrt, against the gate
    "groundtruth": "harness.groundtruth",  # copies of scenes against Mitsuba's stock direct and path
    "tables": "harness.tables",        # the paper's tables, regenerated
    "ablate": "harness.ablate",        # sweeps and the speed-accuracy trade
    "stability": "harness.stability",  # numerical stress report
    "bench": "harness.bench",          # speed against Mitsuba on identical work
    "backends": "harness.backends",    # CUDA images against LLVM images of the same variant
    "report": "harness.report",        # one static HTML page of the stored results
    "structures": "harness.structures",  # acceleration structures side by side, with Mitsuba
}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            print(f"unknown command {argv[0]!r}", file=sys.stderr)
        print("usage: python -m harness {" + ",".join(COMMANDS) + "} [options]", file=sys.stderr)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    module = importlib.import_module(COMMANDS[argv[0]])
    from gridrt import BackendError
    from gridrt.cli import Interrupted, interrupts_as_exceptions
    from harness.cluster import ClusterError
    try:
        with interrupts_as_exceptions():
            return int(module.main(argv[1:]) or 0)
    except (BackendError, ClusterError) as e:  # cannot run here as asked: say why, as a usage error
        print(f"{argv[0]}: {e}", file=sys.stderr)
        return 2
    except (Interrupted, KeyboardInterrupt) as e:  # Ctrl-C or SIGTERM: files being written stay as they were
        e = e if isinstance(e, Interrupted) else Interrupted(signal.SIGINT)
        print(f"{argv[0]}: {e}", file=sys.stderr)
        return e.status


if __name__ == "__main__":
    sys.exit(main())
