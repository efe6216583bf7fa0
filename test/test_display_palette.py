"""The field display's palette meets WCAG 2.1 contrast for sunlight: text >= 4.5:1 against every
background it sits on, graphics (status symbols, links, map cells, ellipses) >= 3:1 against the plan;
in the normal and the high-contrast palette. Computed from the colours in app.css itself."""

import re
from pathlib import Path

import pytest

CSS = (Path(__file__).resolve().parent.parent / "tls_registration" / "display" / "static" / "app.css").read_text()


def _block(selector: str) -> dict[str, str]:
    m = re.search(re.escape(selector) + r"\s*\{(.*?)\}", CSS, re.S)
    assert m, selector
    return dict(re.findall(r"--([\w-]+):\s*(#[0-9a-fA-F]{6})", m.group(1)))


def luminance(hex_colour: str) -> float:
    """WCAG 2.1 relative luminance of an sRGB colour."""
    c = [int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)]
    lin = [x / 12.92 if x <= 0.04045 else ((x + 0.055) / 1.055) ** 2.4 for x in c]
    return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]


def contrast(a: str, b: str) -> float:
    la, lb = sorted((luminance(a), luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def test_contrast_formula():
    assert contrast("#000000", "#ffffff") == pytest.approx(21.0)
    assert contrast("#777777", "#ffffff") == pytest.approx(4.48, abs=0.01)


@pytest.mark.parametrize("palette", [":root", "body.hc"])
def test_palette_contrast(palette, capsys):
    p = _block(palette)
    text = {k: v for k, v in p.items() if k.startswith("text-")}
    bgs = {k: v for k, v in p.items() if k.startswith("bg-")}
    gfx = {k: v for k, v in p.items() if k.startswith("gfx-")}
    hdr_text = {k: v for k, v in p.items() if k.startswith("hdr-text-")}
    assert len(text) >= 4 and len(bgs) >= 4 and len(gfx) >= 12 and len(hdr_text) >= 5
    rows = []
    for t, tc in text.items():
        for b, bc in bgs.items():
            rows.append((t, b, contrast(tc, bc), 4.5))
    for g, gc in gfx.items():
        rows.append((g, "bg-plan", contrast(gc, p["bg-plan"]), 3.0))
    for t, tc in hdr_text.items():
        for b in ("hdr-bg", "hdr-chip"):
            rows.append((t, b, contrast(tc, p[b]), 4.5))
    with capsys.disabled():
        worst = sorted(rows, key=lambda r: r[2] / r[3])[:6]
        print(f"\n{palette}: lowest ratios " + ", ".join(f"{a}/{b} {c:.2f}:1 (>= {m})" for a, b, c, m in worst))
    bad = [(a, b, round(c, 2), m) for a, b, c, m in rows if c < m]
    assert not bad, bad
    # status by shape and colour: the status colours differ in lightness too, not by hue only
    lum = sorted(luminance(p[k]) for k in ("gfx-ok", "gfx-check", "gfx-fail", "gfx-pend"))
    assert len(set(round(x, 3) for x in lum)) == 4
