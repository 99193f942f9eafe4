"""``pancoat convergence SCENE.toml --dt ...``: error of the scene's key outputs against a
fine reference run, beside each run's wall time (pancoat.core.convergence).
``--shapes exact,10,26,66,178``: instead, the scene's bodies as the exact tablet and as
multi-sphere tablets at the scene's own dt, each compared with the exact tablet."""
from __future__ import annotations

import json
import sys


def main(args) -> int:
    from pancoat.console import EXIT_INPUT, EXIT_NUMERICAL, EXIT_OK
    from pancoat.core import convergence
    from pancoat.core.scene import SceneError
    from pancoat.core.simulation import NumericalFailure
    try:
        dts = [float(x) for x in str(args.dt).split(",") if x.strip()]
        if not dts or any(not d > 0 for d in dts):
            raise ValueError
    except ValueError:
        print(f"--dt {args.dt}: must be a comma-separated list of time steps > 0 [s], e.g. 1e-6,2e-6,5e-6",
              file=sys.stderr)
        return EXIT_INPUT
    if args.reference is not None and not args.reference > 0:
        print(f"--reference {args.reference}: must be a time step > 0 [s]", file=sys.stderr)
        return EXIT_INPUT
    metrics = [m for m in str(args.metric).split(",") if m] if args.metric else None
    log = None if args.quiet else (lambda s: print("pancoat convergence: " + s, file=sys.stderr, flush=True))
    shapes = None
    if getattr(args, "shapes", None):
        try:
            shapes = convergence.parse_shapes(args.shapes)
        except ValueError as e:
            print(str(e), file=sys.stderr)
            return EXIT_INPUT
    try:
        if shapes is not None:
            # shape fidelity: the scene's own dt for every representation (--dt unused)
            st = convergence.shape_study(args.scene, shapes, metrics, overrides=args.set or (), log=log)
        else:
            st = convergence.study(args.scene, dts, args.reference, metrics, overrides=args.set or (),
                                   include_auto=not args.no_auto, log=log)
    except SceneError as e:
        print(str(e), file=sys.stderr)
        return EXIT_INPUT
    except ValueError as e:
        print(f"pancoat convergence: {e}", file=sys.stderr)
        return EXIT_INPUT
    except NumericalFailure as e:
        print(f"pancoat convergence: {e}", file=sys.stderr)
        return EXIT_NUMERICAL
    print(st.table())
    print(f"total wall time {st.wall_seconds:.1f} s (engine time per run above; the machine may be shared)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(st.to_dict(), f, indent=1)
    if args.plot:
        from pancoat import plots
        (plots.shape_plot if shapes is not None else plots.convergence_plot)(st, args.plot)
        print(f"plot: {args.plot}")
    return EXIT_OK
