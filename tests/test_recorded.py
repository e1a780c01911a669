"""The records of the published experiments (tests/recorded.py): what is run again, and what a moved
episode or a missing record does."""

import doctest

import numpy as np
import pytest
import recorded


@pytest.fixture()
def records(tmp_path, monkeypatch):
    monkeypatch.setattr(recorded, "RECORDS", tmp_path)
    return tmp_path


def episodes_of(moved=None):
    """A `run` that logs the seeds it is given; seed 13's episode alone is held, seed `moved`'s
    time one ulp later."""
    calls = []

    def run(seeds):
        calls.append(list(seeds))
        t = [np.float64(s / 7) for s in seeds]
        return [{"seed": s, "held": s == 13, "t": np.nextafter(t, 9.0) if s == moved else t} for s, t in zip(seeds, t)]

    return run, calls


def test_the_doctests():
    assert doctest.testmod(recorded).failed == 0


def test_a_written_record_is_read_back_and_its_sample_run_again(records, monkeypatch):
    monkeypatch.setenv("RIP_GYM_RECORDS", "write")
    run, calls = episodes_of()
    written = recorded.episodes("g", "cell", run, range(25))
    assert calls == [list(range(25))] and (records / "g.json").exists()
    monkeypatch.delenv("RIP_GYM_RECORDS")
    run, calls = episodes_of()
    assert recorded.episodes("g", "cell", run, range(25)) == written
    assert calls == [[0, 10, 20, 13]]  # the stride, and the one held episode
    run, calls = episodes_of()
    assert recorded.episodes("g", "cell", run, range(25), rerun=False) == written and calls == []
    monkeypatch.setenv("RIP_GYM_RECORDS", "check")
    run, calls = episodes_of()
    recorded.episodes("g", "cell", run, range(25), rerun=False)
    assert calls == [list(range(25))]


def test_an_episode_that_moved_by_one_ulp_fails_with_its_seed(records, monkeypatch):
    monkeypatch.setenv("RIP_GYM_RECORDS", "write")
    recorded.episodes("g", "cell", episodes_of()[0], range(25))
    monkeypatch.delenv("RIP_GYM_RECORDS")
    with pytest.raises(AssertionError, match=r"1 of 4 episodes run again differ .*\nseed 20: recorded"):
        recorded.episodes("g", "cell", episodes_of(moved=20)[0], range(25))


def test_a_missing_record_or_other_seeds_say_how_to_write_it(records, monkeypatch):
    with pytest.raises(AssertionError, match=r"no record 'cell' of seeds 0–24: write it with RIP_GYM_RECORDS=write"):
        recorded.episodes("g", "cell", episodes_of()[0], range(25))
    monkeypatch.setenv("RIP_GYM_RECORDS", "write")
    recorded.episodes("g", "cell", episodes_of()[0], range(25))
    monkeypatch.delenv("RIP_GYM_RECORDS")
    with pytest.raises(AssertionError, match="of seeds 0–9"):
        recorded.episodes("g", "cell", episodes_of()[0], range(10))


def test_an_unknown_mode_is_refused(records, monkeypatch):
    monkeypatch.setenv("RIP_GYM_RECORDS", "al")
    with pytest.raises(ValueError, match="RIP_GYM_RECORDS='al': expected one of sample, check, write"):
        recorded.episodes("g", "cell", episodes_of()[0], range(25))
