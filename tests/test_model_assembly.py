"""The model assembly per element (fpend/model.py ``build_model``: each element's arrays at once,
the links' pattern of B kept per process) builds the model the former loop per instance built
(tests/model_reference.py), every field to the bit, on the shipped configs, the network cases,
hand-made mixes and random valid configs."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import model_reference as reference
import networks_cases as cases
import numpy as np
import pytest
from chain_texts import SPRING_AND_CREEP
from fuzz_configs import LIMITS, element
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpend.config import parse_config_data, parse_config_text
from fpend.config.loading import parse_config_template
from fpend.incidence import link_pattern
from fpend.model import build_model

REPO = Path(__file__).resolve().parents[1]


def differences(a, b, where: str = "model") -> list[str]:
    """Where two assembled objects differ: type, dtype, shape, bits of every array and float."""
    if type(a) is not type(b):
        return [f"{where}: {type(a).__name__} vs {type(b).__name__}"]
    if isinstance(a, np.ndarray):
        # the flags too: numba compiles a kernel per kind of array it gets (read-only, layout)
        same = (a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
                and a.flags.writeable == b.flags.writeable and a.flags.c_contiguous == b.flags.c_contiguous)
        if not same and where.endswith((".rows", ".cols")) and a.flags.writeable != b.flags.writeable:
            same = a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()  # kept patterns: read only
        return [] if same else [f"{where}: {a!r} vs {b!r}"]
    if isinstance(a, float):
        return [] if struct.pack("<d", a) == struct.pack("<d", b) else [f"{where}: {a!r} vs {b!r}"]
    if isinstance(a, (list, tuple)):
        if len(a) != len(b):
            return [f"{where}: {len(a)} vs {len(b)} items"]
        return [d for k, (x, y) in enumerate(zip(a, b, strict=True)) for d in differences(x, y, f"{where}[{k}]")]
    if isinstance(a, dict):
        if list(a) != list(b):
            return [f"{where}: keys {list(a)} vs {list(b)}"]
        return [d for k in a for d in differences(a[k], b[k], f"{where}[{k!r}]")]
    if dataclasses.is_dataclass(a):
        return [d for f in dataclasses.fields(a) for d in differences(getattr(a, f.name), getattr(b, f.name),
                                                                       f"{where}.{f.name}")]
    if hasattr(a, "__dict__"):
        return differences(vars(a), vars(b), where)
    return [] if a == b else [f"{where}: {a!r} vs {b!r}"]


def assert_same_assembly(config) -> None:
    found = differences(build_model(config), reference.build_model(config))
    assert not found, found[:5]


SHIPPED = sorted(p.stem for p in (REPO / "configs").glob("*.toml"))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_configs_assemble_as_before(name):
    path = REPO / "configs" / name
    from fpend.config import load_config

    assert_same_assembly(load_config(path.with_suffix(".toml")).config)


def _network_texts():
    texts = []
    for name in cases.case_names(("N1", "N2", "N3")):
        texts.append((name, cases.config_text(cases.load_case(name), 1.0, 1e-2)))
    for family in (("S1",), ("S2",), ("G1",)):
        try:
            names = cases.case_names(family)
        except RuntimeError:
            continue
        case = cases.load_case(names[0])
        for maker in (cases.exact_chain_text, cases.spherical_text):
            try:
                texts.append((f"{names[0]}-{maker.__name__}", maker(case, 1.0, 1e-2)))
            except (KeyError, ValueError):
                pass
    return texts


@pytest.mark.parametrize("name, text", _network_texts(), ids=lambda v: v if isinstance(v, str) and "\n" not in v else "")
def test_network_cases_assemble_as_before(name, text):
    assert_same_assembly(parse_config_text(text, name).config)


MIXED = """\
[system]
pendula = 5
ends = "fixed"
[[node]]
name = "a"
[[element]]
kind = "spring"
arm = 0.5
stiffness = 2.0
cubic = 0.25
[[element]]
kind = "spring"
arm = 0.75
stiffness = 3.0
links = [[1, 3], [5, 0], [0, 2], [2, "a"]]
[[element]]
kind = "damper"
arm = 0.5
coefficient = 0.1
links = []
[[element]]
kind = "hereditary"
arm = 0.5
stiffness = 2.0
stiffness_long = 1.0
relaxation_time = 0.5
links = [[1, 2], [3, 4]]
[[element]]
kind = "hereditary"
arm = 0.4
stiffness_long = 1.0
terms = [{stiffness = 1.0, relaxation_time = 0.3}, {stiffness = 0.5, relaxation_time = 2.0}, {stiffness = 0.25, relaxation_time = 7.0}]
[[element]]
kind = "hereditary"
arm = 0.4
stiffness_long = 1.0
terms = [{stiffness = 1.0, relaxation_time = 0.3}, {stiffness = 0.5, relaxation_time = 2.0}, {stiffness = 0.25, relaxation_time = 7.0}, {stiffness = 0.1, relaxation_time = 9.0}]
links = []
[[element]]
kind = "creep"
arm = 0.5
c0 = 0.5
c_alpha = 1.0
alpha = 0.7
links = [["a", 4]]
[[element]]
kind = "creep"
arm = 0.5
c0 = 0.2
c_alpha = 0.3
alpha = 0.3
derivative = "caputo"
[[element]]
kind = "creep"
arm = 0.6
c0 = 0.1
c_alpha = 0.4
alpha = 0.7
links = [[2, 5]]
[[load]]
kind = "constant"
value = 0.1
pendulum = 2
[initial]
angle = [0.1, 0.0, 0.0, 0.0, -0.1]
[solve]
backend = "timestep"
t_end = 1.0
dt = 1e-3
output_dt = 1e-2
"""


THERMO = """\
[[element]]
kind = "thermo"
arm = 0.5
stiffness = 1.0
dilatation = 0.01
natural_length = 0.2
temperature = "hot"
links = [[1, 2], [2, 3]]
[[element]]
kind = "thermo"
arm = 0.3
stiffness = 2.0
dilatation = 0.02
temperature = "cold"
[temperature.cold]
kind = "constant"
value = 1.5
[temperature.hot]
kind = "harmonic"
mean = 3.0
amplitude = 1.0
frequency = 2.0
"""


def without_nodes(text: str) -> str:
    return text.replace('[[node]]\nname = "a"\n', "").replace(', [2, "a"]', "").replace('[["a", 4]]', "[[3, 4]]")


@pytest.mark.parametrize("variant", ["nodes", "thermo"])
def test_a_mix_of_every_element_kind_assembles_as_before(variant):
    # thermo elements and massless nodes do not go together (not implemented)
    text = MIXED if variant == "nodes" else without_nodes(MIXED).replace("[[load]]", THERMO + "[[load]]")
    config = parse_config_text(text, "mixed.toml").config
    assert len(config.node) == (variant == "nodes")
    assert sum(e.kind == "thermo" for e in config.element) == 2 * (variant == "thermo")
    assert build_model(config).hereditary.params["term_stiffness"].shape[1] == 4  # from the element without links
    assert_same_assembly(config)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(min_value=1, max_value=5).flatmap(
    lambda n: st.tuples(st.just(n), st.lists(element(n), max_size=5), st.sampled_from(["free", "fixed", "fixed-free", "free-fixed"]))))
def test_random_valid_configs_assemble_as_before(drawn):
    n, elements, ends = drawn
    data = {"system": {"pendula": n, "ends": ends}, "element": elements,
            "initial": {"angle": [0.1 * (k + 1) for k in range(n)]},
            "solve": {"backend": "timestep", "t_end": 1.0, "dt": 1e-2, "output_dt": 0.1}, "limits": dict(LIMITS)}
    assert_same_assembly(parse_config_data(data).config)


def test_the_comparison_sees_a_changed_bit():
    config = parse_config_text(MIXED, "mixed.toml").config
    model = build_model(config)
    springs = model.springs
    arms = springs.arms.copy()
    arms[-1] = np.nextafter(arms[-1], 2.0)
    assert differences(dataclasses.replace(model, springs=dataclasses.replace(springs, arms=arms)), model)
    assert differences(dataclasses.replace(model, gravity=-0.0), dataclasses.replace(model, gravity=0.0))


def test_the_kept_link_patterns_are_read_only_and_shared():
    text = without_nodes(MIXED)
    first, second = (build_model(parse_config_text(text, "mixed.toml").config) for _ in range(2))
    assert first.springs is not second.springs  # other element objects: sets of their own
    assert first.springs.coordinates is second.springs.coordinates  # the same links and arms: one B
    longer = build_model(parse_config_text(text.replace("arm = 0.75", "arm = 0.8"), "mixed.toml").config)
    assert longer.springs.coordinates is not first.springs.coordinates  # another arm: its own B ...
    assert longer.springs.coordinates.rows is first.springs.coordinates.rows  # ... on the same pattern
    assert not differences(longer, reference.build_model(parse_config_text(text.replace("arm = 0.75", "arm = 0.8"),
                                                                           "mixed.toml").config))
    with pytest.raises(ValueError):
        first.springs.coordinates.rows[0] = 3
    pattern = link_pattern(((0, 1), (1, 2)))
    assert [a.tolist() for a in pattern] == [[0, 1, 1], [0, 0, 1], [1.0, -1.0, 1.0]]


CHAIN = """\
[system]
pendula = 4
ends = "fixed"
""" + SPRING_AND_CREEP + """\
[[element]]
kind = "hereditary"
arm = 0.5
stiffness = 2.0
stiffness_long = 1.0
relaxation_time = 0.5
links = [[1, 3]]
[initial]
angle = [0.1, 0.0, 0.0, -0.1]
[solve]
backend = "timestep"
t_end = 1.0
dt = 1e-3
output_dt = 1e-2
"""


def test_the_sets_of_elements_a_point_leaves_alone_are_the_last_models_and_as_built_anew():
    template = parse_config_template(CHAIN, "chain.toml")
    base = build_model(template.load(("element.0.stiffness=1.5",)).config)
    point = template.load(("element.0.stiffness=2.5",)).config
    model = build_model(point)
    assert model.springs is not base.springs and model.springs.params["stiffness"][0] == 2.5
    assert model.creep[0].elements is base.creep[0].elements  # the same creep element: its set kept
    assert model.hereditary is base.hereditary and model.dampers is base.dampers
    assert not differences(model, reference.build_model(point))  # what a fresh assembly gives
    # the same elements on other ends: built anew; another element list: as a fresh assembly
    ends = template.load(("element.0.stiffness=2.5", 'system.ends="free"')).config
    assert ends.element[1] is point.element[1]
    other = build_model(ends)
    assert other.creep[0].elements is not model.creep[0].elements
    assert not differences(other, reference.build_model(ends))
    wider = template.load(('element=[{kind = "spring", arm = 0.5, stiffness = 1.0}]',)).config
    assert not differences(build_model(wider), reference.build_model(wider))
    # a point changing the creep element: its set anew
    again = template.load(("element.0.stiffness=2.5", "element.1.c0=0.25")).config
    changed = build_model(again)
    assert changed.creep[0].elements is not model.creep[0].elements
    assert changed.creep[0].elements.params["c0"].tolist() == [0.25] * 5
    assert not differences(changed, reference.build_model(again))
