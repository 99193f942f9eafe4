"""The stages of a step, built once from the scene.

:func:`for_scene` is the one place that decides what a step runs: a dry scene gets no
liquid stage, a scene of spheres or tablets no member stage.  The list goes to the
engine, which runs it in order every step (core/_engine.pyx ``_run_stage``) and reads it
back (``Engine.stages``); ``pancoat run --explain`` prints what the engine holds.
:func:`between_steps` lists what runs between steps at its own interval (the spray
casts); ``--explain`` prints those too, and only when the scene has them.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Stage:
    name: str      # the engine's name (core/_engine.pyx STAGES)
    what: str      # one line for --explain


#: what each stage does, by name
WHAT = {
    "place_members": "clump members follow their bodies' poses (x + R offset)",
    "neighbours": "Verlet list from a cell list, rebuilt when a particle has moved half the skin",
    "contacts_dry": "particle-particle and particle-wall forces through the contact table",
    "contacts_wet": "the same, with each contact's liquid bridge (capillary Eq. 2.54)",
    "contacts_members": "member-member and member-wall forces through the contact table",
    "overlap_guard": "the step's deepest overlap against the guard's limit",
    "liquid_dashpots": "viscous Eq. 2.55/2.57 as exact per-bridge dashpots (stable at any dt)",
    "integrate": "leapfrog (Eq. 2.3-2.4) and the rotation; the speed bound folded in",
    "end_of_step": "motion budget, drum turn, guard verdict, list displacement check",
}


#: what each between-steps stage does (run by core/simulation.py at its interval, not by
#: the engine)
WHAT_BETWEEN = {
    "spray": "each gun casts its rays; first hits add coating mass to particles (core/spray.py)",
}


def between_steps(scene) -> tuple:
    """The stages the simulation runs between engine steps at their own interval: the
    spray casts, only for a scene with [[spray]]."""
    return (Stage("spray", WHAT_BETWEEN["spray"]),) if scene.sprays else ()


def for_scene(scene, table) -> tuple:
    """The stage list of ``scene`` whose contact table is ``table``
    (core/contact/table.py ``for_scene``)."""
    members = table.pair.on == "members"
    wet = scene.liquid is not None
    names = (["place_members"] if members else []) + ["neighbours"]
    names.append("contacts_members" if members else "contacts_wet" if wet else "contacts_dry")
    names.append("overlap_guard")
    if wet:
        names.append("liquid_dashpots")
    names += ["integrate", "end_of_step"]
    return tuple(Stage(n, WHAT[n]) for n in names)
