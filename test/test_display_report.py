"""The report's reason cells (io/report.py): a short reason in plain words, the whole text and its
statistics folded."""

from tls_registration.io.report import folded, short_reason


def test_reasons_are_short_and_plain_with_the_statistics_folded():
    r = (
        "removed as a blunder by data snooping: |w| = 3.30 > 3.29 on component rz (residual 0.00014 rad; "
        "normalised residual w = v / (s0 sqrt(qvv)) (Baarda))"
    )
    assert short_reason(r) == "left out by the adjustment: it disagrees with the other links"
    cell = folded(r)
    head, rest = cell.split("<details>", 1)
    assert "|w|" not in head and "|w| = 3.30" in rest and "<summary>" in rest
    assert (
        short_reason("controlled: partial redundancy r = 0.45 (controlled), max |w| = 1.2") == "checked by other links"
    )
    long = "overlap too small: " + "x" * 300
    assert len(short_reason(long)) <= 110
    assert folded("4 registrations") == "4 registrations"  # nothing to fold
    assert "&lt;b&gt;" in folded("<b>; more")  # escaped
