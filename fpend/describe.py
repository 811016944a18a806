"""What `fpend validate` prints: the derived model in [H1]'s normalized terms (docs/MODEL.md §2-4)."""

from __future__ import annotations

import numpy as np

from .backends import REGISTRY, choose_backend
from .config import CreepElement, DamperElement, HereditaryElement, SpringElement, ThermoElement
from .model import WALL, Model, default_links, frozen


def hereditary_kernels(stiffness_long: float, terms: list[tuple[float, float]]) -> dict[str, object]:
    """Relaxation and retardation kernels of a Prony element (docs/MODEL.md §2).

    Relaxation modulus ``E(t) = ct + sum c_k e^{-t/n_k}``, momentary ``c = E(0)``, prolonged ct.
    Relaxation form ``P = -c [x - int R x]`` with ``R(s) = sum_k c_k/(n_k c) e^{-s/n_k}``.
    Retardation form ``x = -(1/c) [P + int K P]`` with ``L{K} = c/E(p) - 1`` where
    ``E(p) = ct + sum c_k n_k p/(n_k p + 1)``: K is a sum of exponentials whose rates are the
    (real, negative) roots of E(p), found here from the numerator polynomial. For one term this
    is ``K(s) = (c - ct)/(n c) e^{-ct s/(n c)}``.
    """
    terms = [(c, n) for c, n in terms if c > 0]
    momentary = stiffness_long + sum(c for c, _ in terms)
    relaxation = [(c / (n * momentary), 1.0 / n) for c, n in terms]
    # numerator of E(p) * prod(n_k p + 1); its roots are the poles of 1/E(p)
    numerator = np.poly1d([stiffness_long])
    denominator = np.poly1d([1.0])
    for _c, n in terms:
        numerator = numerator * np.poly1d([n, 1.0])
        denominator = denominator * np.poly1d([n, 1.0])
    for k, (c, n) in enumerate(terms):
        others = np.poly1d([1.0])
        for m, (_, n2) in enumerate(terms):
            if m != k:
                others = others * np.poly1d([n2, 1.0])
        numerator = numerator + np.poly1d([c * n, 0.0]) * others
    retardation: list[tuple[float, float]] = []
    if terms and stiffness_long > 0:
        for root in np.roots(numerator.coeffs):
            root = float(np.real(root))
            # residue of c/E(p) = c D(p)/N(p) at the root
            residue = momentary * denominator(root) / numerator.deriv()(root)
            retardation.append((residue, -root))
    return {
        "momentary_stiffness": momentary,
        "prolonged_stiffness": stiffness_long,
        "relaxation_kernel": relaxation,  # (amplitude, rate): R(s) = sum a e^{-rate s}
        "retardation_kernel": retardation,
    }


def _kernel_text(pairs: list[tuple[float, float]]) -> str:
    if not pairs:
        return "0"
    return " + ".join(f"{a:.6g} exp(-{r:.6g} s)" for a, r in pairs)


def _link_text(link: tuple) -> str:
    i, j = link
    if WALL in link and not any(isinstance(e, str) for e in link):
        return f"wall-{j or i}"
    return "-".join("wall" if e == WALL and not isinstance(e, str) else str(e) for e in (i, j))


# seconds per (step, past step) pair of the full-history sum, per creep group: 0.25-0.45 us
# measured for 1-32 elements in a group on the project's 2-core machine (Python stepper)
FULL_HISTORY_SECONDS_PER_TERM = 4e-7
FULL_HISTORY_NOTE_SECONDS = 10.0  # warn above this estimate


def full_history_cost(config, model: Model) -> dict[str, float]:
    """Estimated work of `history = "full"` (docs/NUMERICS.md): every step sums all past steps,
    so N steps cost N^2/2 terms per creep group (Richardson adds the dt/2 run: 2.5 N^2)."""
    solve = config.solve
    steps = float(np.ceil(solve.t_end / solve.dt))
    pairs = steps**2 / 2 * (5.0 if solve.extrapolate == "richardson" else 1.0)
    groups = len(model.creep)
    instances = sum(g.elements.count for g in model.creep)
    return {
        "steps": steps,
        "terms": pairs * groups,
        "seconds": pairs * groups * FULL_HISTORY_SECONDS_PER_TERM,
        "bytes": steps * (2 if solve.extrapolate == "richardson" else 1) * (instances * 8 + 100 * groups),
    }


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def warnings(config, model: Model) -> list[str]:
    """Things that are valid but probably not meant: elements that act on no link, a full
    fractional history that will take long."""
    notes = []
    stepper = choose_backend(config.solve.backend, model)[0] is REGISTRY["timestep"]
    if config.solve.history == "full" and model.creep and stepper:
        cost = full_history_cost(config, model)
        if cost["seconds"] > FULL_HISTORY_NOTE_SECONDS:
            notes.append(
                f'history = "full" sums every past step at every step: {int(cost["steps"])} steps,'
                f' {cost["terms"]:.2g} history terms, estimated {_duration(cost["seconds"])} and'
                f' {cost["bytes"] / 2**20:.0f} MiB of history; history = "soe" does the same run in O(N)'
            )
    chain = default_links(model.n, config.system.ends)
    for index, element in enumerate(config.element):
        links = element.links if element.links is not None else chain
        if not links:
            notes.append(
                f"element {index} ({element.kind}) acts on no link: {model.n} {'pendulum' if model.n == 1 else 'pendula'} with ends = "
                f"\"{config.system.ends}\" {'has' if model.n == 1 else 'have'} no chain or wall link (use ends = \"fixed-free\" or links = [[0, 1]])"
            )
    return notes


def network_lines(model: Model) -> list[str]:
    """[H2]'s classification (docs/MODEL.md §5): defined or undefined, internal coordinates,
    the order of the equations, and for nodes their consistent start."""
    from .network import classify  # the network's classification: imported where it is described

    kind = classify(model)
    lines = [
        f"system class: dynamically {'defined' if kind.defined else 'undefined'} ({kind.reason})",
        f"  coordinates: {kind.coordinates} angle(s) + {kind.internal_coordinates} internal (massless node) coordinate(s)",
        f"  pendulum equations: {kind.body_order}",
    ]
    for node, start in zip(kind.nodes, model.initial_node, strict=True):
        lines.append(
            f"  node {node.name!r}: force balance of {', '.join(node.kinds)} elements ({node.order});"
            f" consistent start u(0+) = {start:.6g} m"
        )
    return lines


def geometry_lines(config, model: Model) -> list[str]:
    """Where the elements act (docs/MODEL.md §5): the lever geometry or the true line."""
    system = config.system
    if model.geometry == "small":
        return ["geometry: small (lever arms, x = h (phi_j - phi_i); each pendulum on its own pivot)"]
    pivots = system.pivot_points()
    where = (f"pivots {system.pivot_spacing:g} m apart on the x axis" if system.pivots is None
             else "pivots " + ", ".join("(" + ", ".join(f"{c:g}" for c in p) + ")" for p in pivots))
    lines = [f"geometry: exact (elements along the true line between attachments; {where})"]
    if model.motion == "spherical":
        lines.append("  motion: spherical (theta, psi per pendulum; integrated in the bob directions, no pole singularity)")
        rest = model.spherical.springs.rest_length if model.spherical is not None else np.zeros(0)
    else:
        rest = np.concatenate([s.geometry.rest_length for s in model.element_sets() if s.geometry is not None and s.count])
    if rest.size:
        lines.append("  rest lengths: " + ", ".join(f"{r:.6g}" for r in rest[:10]) + (" ..." if rest.size > 10 else "") + " m")
    return lines


def describe(config, model: Model) -> list[str]:
    """Lines describing the derived model (links, elements, normalized frequencies, back ends)."""
    n = model.n
    lines = [f"title: {config.title}"] if config.title else []
    system = config.system
    lines.append(
        f"system: {n} {'pendulum' if n == 1 else 'pendula'}, ends = {system.ends}, gravity {system.gravity:g} m/s^2 "
        f"({system.gravity_model}), {'linear' if model.is_linear else 'nonlinear'}"
        f"{', with memory' if model.has_memory else ''}"
    )
    inertia = model.inertia
    homogeneous = np.ptp(model.masses) == 0 and np.ptp(model.lengths) == 0
    w0t2 = model.gravity_moment / inertia
    lines.append(
        "  w0t^2 = g/l = " + (f"{w0t2[0]:.6g}" if homogeneous else np.array2string(w0t2, precision=6)) + " 1/s^2"
    )
    lines.append("links:")
    for link in model.all_links():
        lines.append(f"  {_link_text(link)}")
    lines.append("elements (normalized by m l^2 of the first pendulum of the link, docs/MODEL.md §3):")
    chain = default_links(n, system.ends)
    for index, element in enumerate(config.element):
        links = [tuple(x) for x in element.links] if element.links is not None else chain
        pendula = [e for link in links for e in link if not isinstance(e, str) and e != WALL]
        first = pendula[0] if pendula else 1
        scale = element.arm**2 / inertia[first - 1]
        where = "every chain link" if element.links is None else ", ".join(_link_text(x) for x in links)
        if isinstance(element, SpringElement):
            text = f"spring c = {element.stiffness:g}: w0^2 = {element.stiffness * scale:.6g}"
            if element.cubic:
                text += f", cubic eps = {element.cubic:g} 1/m^2"
        elif isinstance(element, DamperElement):
            text = f"damper b = {element.coefficient:g}: 2 delta = {element.coefficient * scale:.6g}"
        elif isinstance(element, CreepElement):
            text = (
                f"creep ({element.derivative}, alpha = {element.alpha:g}): w00^2 = {element.c0 * scale:.6g},"
                f" w0a^2 = {element.c_alpha * scale:.6g}"
            )
        elif isinstance(element, ThermoElement):
            text = (
                f"thermo cT = {element.stiffness:g}, alphaT = {element.dilatation:g} 1/K, l0 = {element.natural_length:g} m,"
                f" temperature {element.temperature!r}: w0T^2 = {element.stiffness * scale:.6g}"
            )
        else:
            assert isinstance(element, HereditaryElement)
            kernels = hereditary_kernels(element.stiffness_long, element.prony_terms())
            text = (
                f"hereditary: momentary c = {kernels['momentary_stiffness']:.6g}, prolonged ct = "
                f"{kernels['prolonged_stiffness']:.6g}, w0h^2 = {kernels['momentary_stiffness'] * scale:.6g}"
                f"\n      relaxation kernel R(s) = {_kernel_text(kernels['relaxation_kernel'])}"
                f"\n      retardation kernel K(s) = {_kernel_text(kernels['retardation_kernel'])}"
            )
        lines.append(f"  [{index}] {text}  (arm {element.arm:g}; {where})")
    lines += network_lines(model)
    lines += geometry_lines(config, model)
    lines += _time_function_lines(config)
    lines += _thermo_mode_lines(model)
    if model.motion == "spherical":
        lines.append("elastic eigenfrequencies: not computed for spherical motion (fpend modes poses planar pendula)")
    else:
        from .backends.modal import elastic_eigenvalues

        values = elastic_eigenvalues(frozen(model))
        freqs = np.sqrt(np.clip(values, 0, None))
        shown = ", ".join(f"{w:.6g}" for w in freqs[:10]) + (" ..." if n > 10 else "")
        about = ", linearized about rest" if model.geometry == "exact" else ""
        lines.append(f"elastic eigenfrequencies (momentary stiffness{about}): {shown} rad/s")
    lines.append("back ends:")
    for name, backend in REGISTRY.items():
        reason = backend.refusal(model)
        lines.append(f"  {name}: " + ("applies" if reason is None else f"does not apply ({reason})"))
    chosen, _ = choose_backend("auto", model)
    lines.append(f"  auto takes: {chosen.name if chosen else 'none'}")
    lines += [f"note: {text}" for text in warnings(config, model)]
    return lines


def _function_text(spec) -> str:
    """One time function of the config in words (docs/MODEL.md §2-3)."""
    kind = spec.kind
    if kind == "constant":
        return f"constant {spec.value:g}"
    if kind == "harmonic":
        return f"{spec.mean:g} + {spec.amplitude:g} cos({spec.frequency:g} t + {spec.phase:g})"
    if kind == "multi-harmonic":
        rows = " + ".join(f"{a:g} cos({w:g} t + {p:g})" for a, w, p in spec.harmonics)
        return f"{spec.mean:g} + {rows}"
    if kind == "random":
        if spec.process == "white":
            return f"white noise around {spec.mean:g}, intensity q = {spec.intensity:g} (E[dT(t) dT(t+s)] = q delta(s))"
        return f"stationary Ornstein-Uhlenbeck around {spec.mean:g}, std {spec.std:g}, correlation time {spec.correlation_time:g} s"
    return f"table {spec.file} ({len(spec.samples()[0])} samples, linear)"


def _time_function_lines(config) -> list[str]:
    lines = []
    if config.temperature:
        lines.append("temperatures (K over the unstressed state):")
        lines += [f"  {name}: {_function_text(spec)}" for name, spec in config.temperature.items()]
    if config.load:
        lines.append("loads (external moments, N m):")
        lines += [f"  pendulum {load.pendulum}: {_function_text(load)}" for load in config.load]
    return lines


def _thermo_mode_lines(model: Model) -> list[str]:
    """Resonances and thresholds of every elastic mode that a temperature modulates (docs/MODEL.md §4).

    Per M-orthonormal mode phi_s: ``xi'' + c xi' + (omega^2 + k T(t)) xi = ...`` with the damping
    rate ``c = phi^T C phi`` and the modulation ``k = phi^T B^T diag(cT alphaT) B phi`` (1/(s^2 K))
    of each temperature. First-order thresholds: principal tongue ``A_c = 2 c omega / k`` (K) for a
    harmonic amplitude; white-noise mean-square boundary ``q_c = 2 c omega^2 / k^2`` (K^2 s). For
    [H1]'s double pendulum these are gamma_c = 4 delta omega_2 / w0T^2 and
    D_c = delta omega_2^2 / (w0T^2 gamma)^2 (c = 4 delta, k = 2 w0T^2 alphaT).
    """
    if not model.thermo.count:
        return []
    from .backends.modal import elastic_eigenproblem

    reference = frozen(model)
    values, vectors = elastic_eigenproblem(reference)
    damping = model.damping_matrix().toarray()
    p = model.thermo.params
    lines = ["thermo resonances and thresholds per mode (first order in the modulation; exact decoupling for"
             " homogeneous chains, docs/MODEL.md §4):"]
    for s, (value, phi) in enumerate(zip(values, vectors.T, strict=True)):
        omega = float(np.sqrt(max(value, 0.0)))
        c = float(phi @ damping @ phi)
        for f, name in enumerate(model.temperature_names):
            coef = np.where(model.thermo_temperature == f, p["stiffness"] * p["dilatation"], 0.0)
            k = float(phi @ (model.thermo.stiffness_matrix(coef) @ phi))
            if abs(k) <= 1e-14 * max(value, 1e-300):
                continue
            function = model.temperatures[f]
            text = (f"  mode {s + 1}: omega_{s + 1} = {omega:.6g} rad/s, c = {c:.6g} 1/s (delta = c/4 = {c / 4:.6g}),"
                    f" k = {k:.6g} 1/(s^2 K) by {name!r}: main resonance at Omega = {omega:.6g}, parametric near"
                    f" {omega / 2:.6g}, principal tongue near {2 * omega:.6g} rad/s")
            lines.append(text)
            dilatations = set(np.asarray(p["dilatation"])[model.thermo_temperature == f].tolist())
            alpha = dilatations.pop() if len(dilatations) == 1 else None
            amplitude_c = 2.0 * c * omega / abs(k)
            gamma = f", gamma_c = alphaT A_c = {alpha * amplitude_c:.6g}" if alpha else ""
            line = f"    principal tongue threshold: amplitude A_c = 2 c omega / k = {amplitude_c:.6g} K{gamma}"
            if function.kind in ("harmonic", "multi-harmonic") and function.rows:  # type: ignore[attr-defined]
                biggest = max(abs(a) for a, _, _ in function.rows)  # type: ignore[attr-defined]
                line += f" (this temperature: {biggest:.6g} K, {'above' if biggest > amplitude_c else 'below'})"
            lines.append(line)
            q_c = 2.0 * c * omega**2 / k**2
            line = f"    white-noise mean-square boundary: intensity q_c = 2 c omega^2 / k^2 = {q_c:.6g} K^2 s"
            if alpha:
                line += f" (D_c = delta omega^2 / (w0T^2 gamma)^2 = {q_c / 2:.6g} with T = T0 w(t), T0 = 1 K)"
            if function.kind == "white":
                q = function.intensity  # type: ignore[attr-defined]
                line += f"; this noise: q = {q:.6g}, q/q_c = D/D_c = {q / q_c:.4g} ({'mean-square stable' if q < q_c else 'mean-square unstable'})"
            lines.append(line)
    return lines if len(lines) > 1 else []
