"""Table 4.1 of the thesis: peak linear speed on the three lines, both controllers."""

import pytest

import biotrack

THESIS_TABLE_4_1 = {
    ("line-4", "backstepping"): 1.461,
    ("line-5", "backstepping"): 2.156,
    ("line-6", "backstepping"): 2.971,
    ("line-4", "bioinspired"): 1.287,
    ("line-5", "bioinspired"): 1.425,
    ("line-6", "bioinspired"): 1.563,
}


@pytest.mark.parametrize(("scenario", "controller"), sorted(THESIS_TABLE_4_1))
def test_peak_speed_within_one_percent_of_the_thesis(scenario, controller):
    sc = biotrack.load_scenario(scenario, {"controller.type": controller})
    peak = biotrack.simulate(sc).metrics().per_run["peak_speed"][0]
    assert peak == pytest.approx(THESIS_TABLE_4_1[scenario, controller], rel=0.01)


def test_the_texts_B_2_does_not_reproduce_the_bioinspired_column():
    """B = 2 (the value printed in the thesis's section 4.1) gives peaks near 1.21/1.29/1.35."""
    peaks = [
        biotrack.simulate(biotrack.load_scenario(name, {"controller.B": 2.0})).metrics().per_run["peak_speed"][0]
        for name in ("line-4", "line-5", "line-6")
    ]
    assert peaks == pytest.approx([1.21, 1.29, 1.35], abs=0.02)
    assert abs(peaks[2] - 1.563) / 1.563 > 0.1
