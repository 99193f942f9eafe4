"""``pancoat check SCENE.toml``: the time step's stability verdict (pancoat.core.stability).

Exit status: 0 when dt is within every interaction's stability limit (or --force is
given), 2 when it is not (one line on stderr naming run.dt, the limit and what to do)
or the scene is invalid.
"""
from __future__ import annotations

import json
import sys


def main(args) -> int:
    from pancoat.console import EXIT_INPUT, EXIT_OK, load_scene_args
    from pancoat.core.scene import SceneError
    from pancoat.core.stability import check_scene
    try:
        scene = load_scene_args(args)
        chk = check_scene(scene)
    except SceneError as e:
        print(str(e), file=sys.stderr)
        return EXIT_INPUT
    if args.json:
        json.dump(chk.to_dict(), sys.stdout, indent=1)
        print()
    else:
        print("\n".join(chk.lines()))
    if not chk.stable:
        if args.force:
            print(f"pancoat check: --force: {chk.refusal()}", file=sys.stderr)
            return EXIT_OK
        print(chk.refusal(), file=sys.stderr)
        return EXIT_INPUT
    return EXIT_OK
