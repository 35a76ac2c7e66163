"""Progress reporting: items pass through untouched; off a terminal, plain log lines are written."""

from __future__ import annotations

import logging

from teacher_drake.progress import progress


def test_items_pass_through_in_order():
    assert list(progress(range(7), desc="x", quiet=True)) == list(range(7))
    assert list(progress(iter(range(5)), desc="x")) == list(range(5))


def test_plain_log_lines_when_not_a_terminal(caplog):
    with caplog.at_level(logging.INFO, logger="dcbf.progress"):
        list(progress(range(20), desc="episodes"))
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 10, lines  # one line per tenth
    assert lines[-1].startswith("episodes: 20/20 (100%)")


def test_quiet_logs_nothing(caplog):
    with caplog.at_level(logging.INFO, logger="dcbf.progress"):
        list(progress(range(20), desc="episodes", quiet=True))
    assert not caplog.records


def test_unknown_length_logs_a_final_count(caplog):
    with caplog.at_level(logging.INFO, logger="dcbf.progress"):
        list(progress((i for i in range(3)), desc="frames"))
    assert [r.getMessage().split(" in ")[0] for r in caplog.records] == ["frames: 3 done"]


def test_a_resumed_job_counts_from_where_it_was(caplog):
    with caplog.at_level(logging.INFO, logger="dcbf.progress"):
        list(progress(range(12, 20), total=20, desc="epoch", initial=12))
    counts = [r.getMessage().split(" in ")[0] for r in caplog.records]
    assert counts == ["epoch: 14/20 (70%)", "epoch: 16/20 (80%)", "epoch: 18/20 (90%)", "epoch: 20/20 (100%)"]
