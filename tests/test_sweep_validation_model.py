"""A sweep's validation of its points (fpend/sweep/worker.py ``check_points``) against the ``--set``
path it stands for: each point parsed with its overrides, its model assembled as ``fpend.api.load``
assembles it (a ModelError refused as a ConfigError at its key), the command's own check on that
run (for simulate: the back end chosen for the assembled model must apply, as the check did
before it could leave the model out) and the output estimate from it; the points also set each
back end by name, so that back ends that refuse the model are among them. The validation assembles a point's model only when the
assembly can refuse the config (``fpend.model.assembly_can_refuse``) or a check needs it, so
every point of the corpus below (the shipped configs and the tests' config texts, each with
overrides at each of its keys: valid values, wrong ones, other types) must give the very outcome
of that reference: the same error message, or no error and the same estimated bytes."""

from __future__ import annotations

import tomllib

import pytest
from test_config_kept_tables import TEXTS, _overrides_of
from test_sweep import fpend_cmd

from fpend import api
from fpend.api import Run
from fpend.backends import REGISTRY
from fpend.config import parse_config_text
from fpend.errors import ConfigError
from fpend.model import ModelError, assembly_can_refuse, build_model
from fpend.sweep import spec
from fpend.sweep.commands import POINT_COMMANDS
from fpend.sweep.runner import validate_points
from fpend.sweep.worker import CheckTask, check_points


def _reference(text: str, items: tuple[str, ...], command: str) -> tuple:
    """One point as ``--set`` validates it, the model always assembled: ("error", message, file,
    line, key), or ("ok", the command's estimated bytes, the model's pendula)."""
    entry = POINT_COMMANDS[command]
    try:
        loaded = parse_config_text(text, "c.toml", items)
        try:  # as fpend.api.load assembled it before assemble_model existed
            model = build_model(loaded.config)
        except ModelError as err:
            raise loaded.error(err.key, str(err)) from None
        run = Run(loaded, model)
        if command == "simulate":  # as fpend simulate refuses before its file, on the assembled model
            if run.config.ensemble is not None:
                api._ensemble_options(run)
            else:
                api.preflight(run, "reference.h5")  # back end, output.energy/elements, [limits]
        elif entry.check is not None:
            entry.check(run)
    except ConfigError as err:
        return ("error", err.message, err.file, err.line, err.key)
    assert model.n == loaded.config.system.pendula  # the estimates read the pendula off the config
    return ("ok", entry.estimate_bytes(run) if entry.estimate_bytes is not None else 0, model.n)


def _expected(reference: tuple, reduce: bool) -> tuple:
    """What the sweep's validation of the point must give (its estimate with the 256 bytes of
    the point's own entries; ``--reduce``: the scalar summaries' size)."""
    if reference[0] == "error":
        return reference
    _, estimate, pendula = reference
    return ("ok", (64 * pendula + 512 if reduce else estimate) + 256)


def _checked(text: str, items: tuple[str, ...], command: str, reduce: bool) -> tuple:
    """The same point through the sweep's validation (one point, no swept dim)."""
    outcome = check_points(CheckTask(text, "c.toml", items, (), (), command, reduce, 0, 1))
    if outcome.error is not None:
        _, message, file, line, key = outcome.error
        return ("error", message, file, line, key)
    return ("ok", outcome.estimate)


@pytest.mark.parametrize("name, text", TEXTS, ids=[name for name, _ in TEXTS])
def test_every_point_is_validated_as_set_validates_it(name, text):
    overrides = _overrides_of(tomllib.loads(text))
    backends = [(f'solve.backend="{name}"',) for name in ("auto", "modal", "series", "timestep")]
    for items in [*backends, *overrides]:
        reference = _reference(text, items, "simulate")
        for reduce in (False, True):
            assert _checked(text, items, "simulate", reduce) == _expected(reference, reduce), (items, reduce)
    for items in overrides[:40]:  # the other commands on the first overrides
        for command in ("modes", "stability", "surface"):
            expected = _expected(_reference(text, items, command), False)
            assert _checked(text, items, command, False) == expected, (items, command)


def test_the_corpus_skips_the_model_often_and_refuses_at_the_model():
    """The comparison above covers points validated without a model and points whose model
    refuses them (exact geometry, nodes), and back ends that refuse the model, with both outcomes."""
    skipped = assembled = refused = 0
    for _, text in TEXTS:
        try:
            config = parse_config_text(text, "c.toml").config
        except ConfigError:
            continue
        if assembly_can_refuse(config):
            assembled += 1
        else:
            skipped += 1
            build_model(config)  # assembles (a failure here would be a refusal the validation misses)
        refused += _reference(text, ('solve.backend="modal"',), "simulate")[0] == "error"
    assert skipped > 20 and assembled > 10 and refused > 10, (skipped, assembled, refused)


EXACT_COINCIDING = """\
[system]
pendula = 2
geometry = "exact"
ends = "free"
pivot_spacing = 0.0
length = 1.0
[[element]]
kind = "spring"
arm = 1.0
stiffness = 2.0
[solve]
backend = "timestep"
t_end = 0.1
dt = 1e-3
"""


def test_a_point_whose_model_is_refused_is_refused_up_front_as_set_refuses_it(tmp_path):
    """A ModelError (attachment points that coincide at rest) is the point's one-line ConfigError
    at the element, before any point runs, with the message ``fpend simulate --set`` gives."""
    (tmp_path / "ex.toml").write_text(EXACT_COINCIDING.replace("pivot_spacing = 0.0", "pivot_spacing = 1.0"))
    grid = spec.make_grid([spec.values_dim("system.pivot_spacing=1.0,0.0")])
    with pytest.raises(ConfigError) as refused:
        validate_points(EXACT_COINCIDING.replace("pivot_spacing = 0.0", "pivot_spacing = 1.0"), "ex.toml", (),
                        grid, "simulate", False)
    assert refused.value.key == "element.0" and "sweep point 2 of 2" in str(refused.value)
    single = fpend_cmd("simulate", "ex.toml", "--set", "system.pivot_spacing=0.0", "-o", "one.h5", cwd=tmp_path)
    swept = fpend_cmd("sweep", "ex.toml", "--values", "system.pivot_spacing=1.0,0.0", "--workers", "1", "-o", "s.h5",
                      cwd=tmp_path)
    assert single.returncode == swept.returncode == 2
    one = single.stderr.strip()
    assert "\n" not in one and "element.0: an element's attachment points coincide" in one
    line = swept.stderr.strip()
    assert "\n" not in line and "Traceback" not in swept.stderr and "internal error" not in line
    assert line.startswith(one.replace("--set system.pivot_spacing", "system.pivot_spacing").split(": an element")[0])
    assert one.split(": ", 2)[2] in line and "(sweep point 2 of 2: system.pivot_spacing=0.0)" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ex.toml"]  # nothing written


def test_a_back_end_that_takes_every_model_refuses_none():
    """``Backend.takes_every_model`` lets the validation skip the model for that back end: its
    refusal must be None for every model of the corpus."""
    takers = [backend for backend in REGISTRY.values() if backend.takes_every_model]
    assert [backend.name for backend in takers] == ["timestep"]
    models = 0
    for _, text in TEXTS:
        try:
            model = build_model(parse_config_text(text, "c.toml").config)
        except (ConfigError, ModelError):
            continue
        models += 1
        assert all(backend.refusal(model) is None for backend in takers)
    assert models > 30


# Where fpend raises a ModelError, and why a sweep's validation may skip the model elsewhere:
# exact geometry and spherical motion (both make assembly_can_refuse true) and the modes of an
# exact-geometry model (geometry_at_rest, after assembly, in the modal check that needs the model).
_MODEL_ERROR_SITES = {("fpend/model.py", "_with_exact_geometry"), ("fpend/model.py", "spatial"),
                      ("fpend/model.py", "geometry_at_rest")}


def test_every_model_error_is_raised_where_assembly_can_refuse_says_it_can() -> None:
    """A tripwire for :func:`fpend.model.assembly_can_refuse`: a new ``raise ModelError`` anywhere
    in fpend fails this test until that function (and the list above) is revisited, so that a
    sweep's validation never skips an assembly that can refuse a point."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    sites: set[tuple[str, str]] = set()

    def visit(node: ast.AST, path: str, function: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                visit(child, path, child.name)  # the innermost function names the site
                continue
            if (isinstance(child, ast.Raise) and isinstance(child.exc, ast.Call)
                    and getattr(child.exc.func, "id", None) == "ModelError"):
                sites.add((path, function))
            visit(child, path, function)

    for path in sorted((root / "fpend").rglob("*.py")):
        visit(ast.parse(path.read_text()), path.relative_to(root).as_posix(), "<module>")
    assert sites == _MODEL_ERROR_SITES


SPRING_PAIR = """\
[system]
pendula = 2
[[element]]
kind = "spring"
arm = 1.0
stiffness = 2.0
[[element]]
kind = "damper"
arm = 1.0
coefficient = 0.1
[initial]
angle = [0.1, 0.0]
[solve]
backend = "auto"
t_end = 1.0
dt = 1e-3
output_dt = 0.01
"""


@pytest.mark.parametrize("key, values, bad, blamed", [
    ("limits.steps", "1e10,100", "100", "solve.t_end"),  # [limits]: the single run's estimate refuses it
    ("solve.backend", '"auto","modal"', '"modal"', "output.energy"),  # energy needs the stepper
])
def test_a_point_the_single_run_refuses_before_its_file_is_refused_up_front(tmp_path, key, values, bad, blamed):
    """What ``fpend simulate --set`` refuses before opening its file ([limits], a back end that
    cannot give ``output.energy``) a sweep refuses up front, with the same one line and nothing
    written (it used to run such a point and record status 2)."""
    text = SPRING_PAIR + ("[output]\nenergy = true\n" if blamed == "output.energy" else "")
    (tmp_path / "c.toml").write_text(text)
    single = fpend_cmd("simulate", "c.toml", "--set", f"{key}={bad}", "-o", "one.h5", cwd=tmp_path)
    swept = fpend_cmd("sweep", "c.toml", "--values", f"{key}={values}", "--workers", "1", "-o", "s.h5", cwd=tmp_path)
    assert single.returncode == swept.returncode == 2, (single.stderr, swept.stderr)
    one, line = single.stderr.strip(), swept.stderr.strip()
    assert "\n" not in one and "\n" not in line and "Traceback" not in swept.stderr
    assert blamed in one and blamed in line
    assert one.split(f"{blamed}: ", 1)[1] in line and "(sweep point 2 of 2" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]  # nothing written
