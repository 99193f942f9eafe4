"""``pancoat material``: material keys from single-particle tests (pancoat.core.material_tests)."""
from __future__ import annotations

import json
import os
import sys

from pancoat.console import EXIT_INPUT, EXIT_OK


def _fmt(est, scale: float = 1.0, unit: str = "", digits: int = 4) -> str:
    v, sd = est.value * scale, est.sd * scale
    return f"{v:.{digits}g} ± {sd:.2g}{(' ' + unit) if unit else ''}"


def cmd_material(args) -> int:
    from pancoat.core import material_tests as mt
    try:
        if args.test == "indentation":
            h, p = mt.read_curve(args.file, args.depth_unit, args.load_unit)
            r = mt.oliver_pharr(h, p, indenter=args.indenter, indenter_diameter=args.indenter_diameter * 1e-3,
                                indenter_modulus=args.indenter_modulus * 1e9, indenter_poisson=args.indenter_poisson,
                                poisson=args.poisson, fit_fraction=args.fit_fraction, epsilon=args.epsilon)
        else:
            d = mt.read_columns(args.file, 2)
            r = mt.drop_restitution(d[:, 0], d[:, 1], kind=args.columns)
    except mt.MaterialTestError as e:
        print(f"pancoat material {args.test}: {e}", file=sys.stderr)
        return EXIT_INPUT
    if args.plot:
        from pancoat.plots import indentation_plot
        os.makedirs(os.path.dirname(os.path.abspath(args.plot)), exist_ok=True)
        if args.test == "indentation":
            indentation_plot(r, h, p, args.plot)
        else:
            print("pancoat material drop: --plot draws the indentation curve only; ignored", file=sys.stderr)
    if args.json:
        from pancoat.core.analysis import json_clean
        print(json.dumps(json_clean(r.to_dict()), indent=1))
        return EXIT_OK
    if args.test == "indentation":
        print(f"{args.file}: {len(h)} points; peak {r.max_load * 1e3:.4g} mN at {r.max_depth * 1e6:.4g} um; "
              f"Eq. 3.1 fitted to the upper {args.fit_fraction:.0%} of the unloading branch "
              f"({r.fit_points} points, rms {r.fit_rms * 1e3:.2g} mN)")
        print(f"  n = {_fmt(r.exponent, digits=4)}, h_0 = {_fmt(r.final_depth, 1e6, 'um')}, "
              f"S = {_fmt(r.stiffness, 1e-3, 'N/mm')}, eps = {r.epsilon:.3g}")
        print(f"  contact depth h_c = {r.contact_depth * 1e6:.4g} um, area A_c = {r.contact_area * 1e6:.4g} mm^2 "
              f"({r.indenter}{', diameter %g mm' % args.indenter_diameter if r.indenter == 'sphere' else ''})")
        print(f"  reduced modulus E_r = {_fmt(r.reduced_modulus, 1e-9, 'GPa')}; hardness H = {_fmt(r.hardness, 1e-6, 'MPa')}")
        print(f"  Young's modulus E = {_fmt(r.youngs_modulus, 1e-9, 'GPa')} (nu = {args.poisson:g}; indenter "
              f"E_i = {args.indenter_modulus:g} GPa, nu_i = {args.indenter_poisson:g})")
        for w in r.warnings:
            print(f"  warning: {w}")
    else:
        print(f"{args.file}: {len(r.per_drop)} drops, e per drop " + ", ".join(f"{e:.3f}" for e in r.per_drop))
        print(f"  restitution e = {_fmt(r.restitution, digits=4)} (mean ± standard error); relative energy loss "
              f"1 - e^2 = {_fmt(r.energy_loss, digits=3)}")
    print("scene keys it implies (± one standard uncertainty):")
    for k, e in r.keys.items():
        print(f"  {k} = {e.value:.4g}    # ± {e.sd:.2g}")
    return EXIT_OK


def add_parser(sub) -> None:
    m = sub.add_parser("material", help="material keys from single-particle tests: an indentation curve "
                       "(Oliver-Pharr), a drop test's rebounds")
    m.add_argument("test", choices=["indentation", "drop"])
    m.add_argument("file", help="CSV: indentation, columns depth, load (as measured: loading, then "
                   "unloading); drop, columns before, after (heights or speeds), one drop a row")
    m.add_argument("--depth-unit", default="nm", help="indentation: depth column unit (nm, um, mm, m; default nm)")
    m.add_argument("--load-unit", default="mN", help="indentation: load column unit (uN, mN, N; default mN)")
    m.add_argument("--indenter", default="sphere", help="sphere (default) or berkovich")
    m.add_argument("--indenter-diameter", type=float, default=1.5, metavar="MM",
                   help="sphere indenter diameter [mm] (default 1.5, the dissertation's steel ball)")
    m.add_argument("--indenter-modulus", type=float, default=200.0, metavar="GPA", help="indenter E_i [GPa] (default 200)")
    m.add_argument("--indenter-poisson", type=float, default=0.3, help="indenter nu_i (default 0.3)")
    m.add_argument("--poisson", type=float, default=0.33, help="the sample's Poisson ratio (default 0.33)")
    m.add_argument("--fit-fraction", type=float, default=0.8,
                   help="fit the unloading branch above (1 - f) P_max (default 0.8, as Sec. 3.2)")
    m.add_argument("--epsilon", type=float, default=None, help="eps of Eq. 3.3 (default: from the fitted exponent)")
    m.add_argument("--columns", default="height", help="drop: the columns are heights (default) or speeds")
    m.add_argument("--plot", metavar="FILE.png", help="indentation: the curve, the fit and the tangent")
    m.add_argument("--json", action="store_true", help="the result as JSON on stdout")
    m.set_defaults(func=cmd_material)
