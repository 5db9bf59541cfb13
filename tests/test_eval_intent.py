"""The two intent checks of summary.json: the counterfactual spread and the instruction-flip rate."""

from __future__ import annotations

import torch

from lad_drive.eval.intent import BOTH_TURNS_RULES, endpoint_spread, mirror_instruction, tally_by_wording


def test_the_mirror_of_an_instruction_is_the_same_template_for_the_other_side():
    assert mirror_instruction("Turn left at the next intersection.") == "Turn right at the next intersection."
    assert mirror_instruction("Right turn ahead, then keep left") == "Left turn ahead, then keep right"
    assert mirror_instruction("Follow the lane, no brightness change") == "Follow the lane, no brightness change"


def test_flip_frames_come_from_junctions_where_both_turns_exist():
    assert BOTH_TURNS_RULES.match("Turn-02-L") and BOTH_TURNS_RULES.match("Turn-03-R-dis")
    assert BOTH_TURNS_RULES.match("Turn-04-L")  # a T-junction approached on its stem: left and right exist
    assert not BOTH_TURNS_RULES.match("Turn-05-1") and not BOTH_TURNS_RULES.match("Follow-01-L")


def test_spread_is_the_largest_distance_between_the_intents_endpoints():
    endpoints = torch.tensor([[[10.0, 0.0], [8.0, 6.0], [8.0, -6.0], [10.0, 0.0], [10.0, 1.0], [10.0, -1.0]],
                              [[5.0, 0.0]] * 6])
    torch.testing.assert_close(endpoint_spread(endpoints), torch.tensor([12.0, 0.0]))


def test_the_flip_test_is_split_by_wording():
    """intent.json's ``instruction_flip_by_wording``: which sentences fail the flip test (an unseen wording is
    where a small data set fails it, docs/results.md §16). Frames are counted per sample's instruction text."""
    valid = torch.tensor([[True, True, False], [True, True, True]])  # 5 valid frames: 2 of sample 0, 3 of sample 1
    chosen = torch.tensor([True, True, False, True, True])  # sample 1's first frame is not a turn frame
    flipped = torch.tensor([True, False, True, False, False])
    infos = [{"instruction": "Turn left here.", "mirrored": "Turn right here."},
             {"instruction": "Go left now.", "mirrored": "Go right now."}]
    tally = {}
    tally_by_wording(tally, infos, valid, chosen, flipped)
    tally_by_wording(tally, infos[:1], valid[:1], chosen[:2], flipped[:2])
    assert tally == {"Turn left here.": {"mirrored": "Turn right here.", "frames": 4, "flips": 2},
                     "Go left now.": {"mirrored": "Go right now.", "frames": 2, "flips": 0}}
