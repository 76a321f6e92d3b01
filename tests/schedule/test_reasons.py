"""Reasons counted by kind keep their numbers: ranges over the kind, never ``#``."""

from schedgen.schedule.reasons import summarize_reasons


def test_ranges_and_counts():
    texts = ["throttle 1.159 above limits [0, 1]: insufficient thrust",
             "throttle 1.61 above limits [0, 1]: insufficient thrust; elevator 25 deg at limit",
             "throttle 1.02 above limits [0, 1]: insufficient thrust", "", "alpha 45.6 deg above model data range [-10, 45] deg"]
    out = summarize_reasons(texts)
    assert out[0] == ("throttle 1.02-1.61 above limits [0, 1]: insufficient thrust", 3)
    assert ("alpha 45.6 deg above model data range [-10, 45] deg", 1) in out
    assert ("elevator 25 deg at limit", 1) in out
    assert all("#" not in t for t, _ in out)


def test_negative_ranges_and_unsplit():
    out = summarize_reasons(["beta -3.5 deg; x", "beta -1 deg; x"], split=False)
    assert out == [("beta -3.5 to -1 deg; x", 2)]
