"""Which object region ``choose_object`` takes (``selection.pick_region``)."""

from drake_hiergrasp.features.selection import CUT_MARGIN, pick_region


def test_a_whole_object_is_taken_over_one_cut_by_the_border_that_scores_a_little_more():
    # The robot's grippers, cut by the border of real frames, scored up to 1.5 times the
    # object on the table.
    assert pick_region([0.5, 0.35, 0.8], [True, False, False]) == 2
    assert pick_region([1.4, 0.2, 1.0], [True, False, False]) == 2


def test_a_cut_object_that_scores_far_more_than_every_whole_one_is_taken():
    # A target standing across the image's lower edge among small distractors.
    assert pick_region([0.25, 1.03], [False, True]) == 1
    assert pick_region([0.3, CUT_MARGIN * 0.3 * 1.01], [False, True]) == 1
    assert pick_region([0.3, CUT_MARGIN * 0.3 * 0.99], [False, True]) == 0


def test_the_best_cut_object_is_taken_when_none_is_whole_and_ties_go_to_the_first():
    assert pick_region([0.2, 0.6, 0.4], [True, True, True]) == 1
    assert pick_region([0.7], [False]) == 0
    assert pick_region([0.5, 0.5, 0.1], [False, False, False]) == 0
