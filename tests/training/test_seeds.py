"""``flexmas-train``'s seeds: ASCII digits only, as ``flexmas-eval``'s."""

import pytest

from training.errors import ConfigError
from training.run_config import parse_seeds


@pytest.mark.parametrize("text", ["+1", "\uff11", "1_0", "1-+3", "\u0661"])
def test_seeds_in_other_than_ascii_digits_are_refused(text):
    with pytest.raises(ConfigError, match="must be a list of integers or a range"):
        parse_seeds(text, "seeds")


def test_ascii_seeds_and_ranges_are_read():
    assert parse_seeds("1000-1003", "seeds") == [1000, 1001, 1002, 1003]
    assert parse_seeds(" 7 ", "seeds") == [7]
    assert parse_seeds([3, 4], "seeds") == [3, 4]
