"""The docstring examples (``>>>``) of every jaxloc module run, and print what they show.

One test per docstring with examples, run by :mod:`doctest` in a fresh folder (examples
that write files write them there). An example sees its module's names, and ``np``,
``jnp`` and ``jax``, as NumPy's documentation assumes ``np``; everything else it imports.
Output is compared with ``ELLIPSIS`` and ``NORMALIZE_WHITESPACE``.

Examples that read the recorded datasets are marked ``+SKIP`` (so that a plain
``python -m doctest`` passes without them) and find the data with
``default_data_root()``: here, such a docstring runs in full, its ``+SKIP`` marks
ignored, when ``../shared/data`` is there; it is skipped when it is not (a failure under
``CI=true``, as every test that needs the data).

The examples of :data:`SLOW` (whole pipelines: a simulated world, a fit through the
filter; each takes more than about 3 s, mostly compiling)
are marked ``slow``: ``make test-slow`` runs them, ``make test`` the others.
"""

from __future__ import annotations

import doctest
import importlib
import io
import pkgutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxloc

FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE

SLOW = frozenset(
    [
        "jaxloc.calibration.along_wall",
        "jaxloc.calibration.drives",
        "jaxloc.calibration.evaluation",
        "jaxloc.calibration.fit",
        "jaxloc.calibration.laser",
        "jaxloc.calibration.laser.fit_beam_intrinsics",
        "jaxloc.calibration.losses.candidate_nll",
        "jaxloc.calibration.run_losses",
        "jaxloc.calibration.seeded_tracking",
        "jaxloc.calibration.supervised",
        "jaxloc.calibration.supervised._pooled_nll",
        "jaxloc.calibration.supervised.pooled_measurement_nll",
        "jaxloc.calibration.through_filter",
        "jaxloc.calibration.twisted_pair",
        "jaxloc.calibration.windows",
        "jaxloc.features.aoa",
        "jaxloc.features.twist_aoa",
        "jaxloc.filters.drive_means",
        "jaxloc.filters.gradient_bias",
        "jaxloc.filters.independent",
        "jaxloc.filters.localization",
        "jaxloc.filters.particle_filter",
        "jaxloc.filters.runner",
        "jaxloc.filters.tracking",
        "jaxloc.motion.fused.FusedMotionModel",
        "jaxloc.sensors.appearance",
        "jaxloc.sensors.beam.BeamModel",
        "jaxloc.sensors.tempered",
        "jaxloc.sensors.uwb",
        "jaxloc.sensors.wall_texture",
        "jaxloc.sim.corridor_drives",
        "jaxloc.sim.corridor_rig",
        "jaxloc.sim.laser_camera",
        "jaxloc.sim.laser_world",
        "jaxloc.sim.panorama",
        "jaxloc.sim.panorama_surveys",
        "jaxloc.sim.place_recognition",
        "jaxloc.sim.rf",
        "jaxloc.sim.rig_drives",
        "jaxloc.sim.tours",
        "jaxloc.sim.twist_trials",
        "jaxloc.sim.twisted_device",
        "jaxloc.sim.views",
        "jaxloc.sim.views.revisit_features",
        "jaxloc.solvers",
        "jaxloc.solvers.compass_pose",
        "jaxloc.solvers.compass_pose.pose_fix_summary",
        "jaxloc.solvers.grid_matching",
        "jaxloc.solvers.laser_odometry",
        "jaxloc.solvers.network",
        "jaxloc.solvers.scan_matching",
        "jaxloc.solvers.scan_matching.local_score_grid",
        "jaxloc.solvers.trajectory",
        "jaxloc.solvers.twist_pose",
        "jaxloc.vision.camera",
    ]
)


def _docstrings() -> list[doctest.DocTest]:
    names = [m.name for m in pkgutil.walk_packages(jaxloc.__path__, "jaxloc.")]
    finder = doctest.DocTestFinder()
    found = []
    for name in ["jaxloc", *sorted(names)]:
        module = importlib.import_module(name)
        found += [test for test in finder.find(module) if test.examples]
    return sorted(found, key=lambda test: test.name)


DOCSTRINGS = _docstrings()


def _needs_data(test: doctest.DocTest) -> bool:
    """Whether the docstring reads the datasets: it names ``default_data_root()`` and
    marks examples ``+SKIP``."""
    examples = test.examples
    return any("default_data_root()" in example.source for example in examples) and any(
        example.options.get(doctest.SKIP) for example in examples
    )


def test_the_examples_are_found_and_slow_names_exist():
    assert len(DOCSTRINGS) > 100
    assert sum(len(test.examples) for test in DOCSTRINGS) > 300
    assert SLOW <= {test.name for test in DOCSTRINGS}


@pytest.mark.parametrize(
    "test",
    [
        pytest.param(test, id=test.name, marks=[pytest.mark.slow] if test.name in SLOW else [])
        for test in DOCSTRINGS
    ],
)
def test_docstring_examples(test, tmp_path, monkeypatch, request):
    if _needs_data(test):
        request.getfixturevalue("data_dir")  # skips, or fails under CI=true, without it
        for example in test.examples:
            example.options.pop(doctest.SKIP, None)
    monkeypatch.chdir(tmp_path)
    test.globs = {**test.globs, "np": np, "jnp": jnp, "jax": jax}
    output = io.StringIO()
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    try:
        result = runner.run(test, out=output.write, clear_globs=False)
    finally:
        test.globs.clear()
    assert result.failed == 0, output.getvalue()
