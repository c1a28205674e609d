"""Fixtures shared by several test files."""

from __future__ import annotations

import dataclasses

import pytest


@pytest.fixture(scope="session")
def small_demo_dir(tmp_path_factory):
    """The demo scene's first second at 10 fps through a 160 x 120 camera (10 frames), as a sequence folder."""
    from occlupose.demo import demo_scenario
    from occlupose.sim.simulate import simulate

    scenario = demo_scenario(duration_s=1.0)
    small = {"fx": 142.5, "fy": 142.5, "cx": 79.5, "cy": 59.5, "width": 160, "height": 120}
    camera = dataclasses.replace(scenario.cameras[0], intrinsics=small)
    out = tmp_path_factory.mktemp("small_demo") / "seq"
    simulate(dataclasses.replace(scenario, cameras=(camera,), fps=10.0), out, progress=False)
    return out
