"""The IK's keyword signature is written three times (prepare, solve_ik, its NumPy twin): they
must stay the same, and every default beyond ``None`` lives in IkOptions."""

from __future__ import annotations

import dataclasses
import inspect

from manipret.ik import solve
from manipret.twins import ik as twin


def test_the_three_ik_signatures_are_one_and_defaults_live_in_ikoptions():
    sigs = [inspect.signature(f) for f in (solve.prepare, solve.solve_ik, twin.solve_ik)]
    params = [[(p.name, p.kind, p.default) for p in s.parameters.values()] for s in sigs]
    assert params[0] == params[1] == params[2]
    defaults = {name: d for name, _, d in params[0] if d is not inspect.Parameter.empty}
    assert set(defaults.values()) == {None} and "options" in defaults
    fields = {f.name for f in dataclasses.fields(solve.IkOptions)}
    assert fields == {"posture_weight", "iterations", "tolerance", "fixed"}
    assert solve.IkOptions().posture_weight == solve.DEFAULT_POSTURE_WEIGHT
