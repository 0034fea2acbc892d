"""The correction the trials keep after joint learning (pick_and_place.joint_keep)."""

import pytest
from pydantic import ValidationError

from softarm.config import StackConfig
from softarm.tasks.pick_and_place_run import keeps_mean


@pytest.mark.parametrize(
    ("rule", "unknown", "expected"),
    [
        ("auto", False, False),
        ("auto", True, True),
        ("best", True, False),
        ("best", False, False),
        ("mean_last_half", False, True),
        ("mean_last_half", True, True),
    ],
)
def test_rule_selects_the_mean_or_the_best(rule: str, unknown: bool, expected: bool) -> None:
    assert keeps_mean(rule, unknown) is expected


def test_default_is_auto_and_a_bad_rule_is_refused() -> None:
    assert StackConfig().pick_and_place.joint_keep == "auto"
    with pytest.raises(ValidationError, match="joint_keep"):
        StackConfig.model_validate({"pick_and_place": {"joint_keep": "last"}})
