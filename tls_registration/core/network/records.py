"""The adjustment's tests in plain words for the network status record: the global test with the variance
components and the inclinometer offset, and the evidence of a data-snooping removal."""

from __future__ import annotations


def components_text(vc: dict) -> str:
    """'; by observation kind (s0_k^2 = v^T P v / r_k, 1 if its sigmas fit): registration 0.52 (r 103.2),
    ...' - which group the variance factor comes from (core/adjustment ``variance_components``)."""
    parts = [
        f"{k} {c['value']:.2f} (r {c['redundancy']:.1f})" for k, c in (vc or {}).items() if c.get("value") is not None
    ]
    return ("; by observation kind (s0_k^2 = v^T P v / r_k, 1 if its sigmas fit): " + ", ".join(parts)) if parts else ""


def global_test_record(res) -> dict:
    """The global test in plain words for the network status record ({} before any adjustment)."""
    if res is None:
        return {}
    gt = res.global_test
    off = offset_text(res.inclinometer_offsets)
    if gt.get("passed") is None:
        return {"passed": True, "text": gt["method"] + off}
    return {
        "passed": gt["passed"],
        "value": f"{gt['value']:.2f}",
        "dof": gt["dof"],
        "lower": f"{gt['lower']:.2f}",
        "upper": f"{gt['upper']:.2f}",
        "text": (
            f"{'passed' if gt['passed'] else 'FAILED'}: v^T P v / s0^2 = {gt['value']:.2f} with "
            f"{gt['dof']} dof, bounds [{gt['lower']:.2f}, {gt['upper']:.2f}] (alpha {gt['alpha']})"
            + components_text(res.variance_components)
            + off
        ),
    }


def offset_text(offsets: dict) -> str:
    """'inclinometer offset o_x 0.300 +- 0.040 mrad, o_y ...' of the adjustment's estimates ('' without)."""
    parts = [
        f"o_x {o['value_mrad'][0]:.3f} +- {o['sigma_mrad'][0]:.3f} mrad, o_y {o['value_mrad'][1]:.3f} +- "
        f"{o['sigma_mrad'][1]:.3f} mrad" + ("" if k == "instrument" else f" ({k})")
        for k, o in (offsets or {}).items()
    ]
    return ("; inclinometer offset " + "; ".join(parts)) if parts else ""


def evidence_text(ev: dict) -> str:
    """Plain words from a data-snooping removal record: the w value, its threshold and the residual."""
    w = ev.get("w") or {}
    if not w:
        return "normalised residual above the critical value"
    res = ev.get("residual", {})
    unit = "m" if w.get("component") in ("x", "y", "z") else "rad"
    text = (
        f"|w| = {abs(w['value']):.2f} > {w['threshold']:.2f} on component {w.get('component')} "
        f"(residual {res.get('value', float('nan')):.4g} {unit}; {w.get('method', '')})"
    )
    alt = ev.get("instead_of")
    if ev.get("rule"):  # removed instead of the registration it conflicts with (adjustment.solve)
        text += "; " + ev["rule"]
    elif alt:
        text += (
            f"; not separable from {alt['id']} (|w| = {abs(alt['w']):.2f} on {alt['component']}): "
            f"the registration is removed, the {alt['kind']} kept - check both"
        )
    return text
