"""The tests' one poll loop: it returns what the probe found, and fails naming what it waited
for once the deadline passed."""

import itertools

import pytest

from tests.waiting import wait_for


def test_it_returns_the_first_truthy_answer():
    answers = itertools.chain([0, None, {}], itertools.repeat({"state": "done"}))
    assert wait_for(lambda: next(answers), 10, "an answer", every_s=0.001) == {"state": "done"}


def test_it_fails_naming_what_it_waited_for_and_the_last_answer():
    with pytest.raises(AssertionError, match=r"the rig's link did not happen .*last: 0"):
        wait_for(lambda: 0, 0.05, "the rig's link", every_s=0.01)
