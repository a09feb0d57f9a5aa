"""Tests of protocol loading, the paper's sequences and schedules, and counterbalancing."""

from __future__ import annotations

import itertools
from collections import Counter

import pytest
import yaml

from protocols import load_protocol
from protocols.counterbalance import (
    assign_sequence,
    condition_orders,
    cyclic_latin_square,
    usage_counts,
    williams_square,
)

PAPER = load_protocol("oudshoorn2018")


def _assign(n_participants: int, n_sequences: int) -> list[int]:
    assigned: list[int] = []
    for _ in range(n_participants):
        assigned.append(assign_sequence(usage_counts(assigned, n_sequences)))
    return assigned


def test_paper_has_twelve_distinct_sequences_in_documented_order() -> None:
    sequences = PAPER.sequences
    assert len(sequences) == 12
    pairs = {(s.condition_order, s.width_order) for s in sequences}
    expected = {
        (order, widths)
        for order in itertools.permutations(("MAN", "REF", "TLC"))
        for widths in ((3.0, 5.0), (5.0, 3.0))
    }
    assert pairs == expected
    assert sequences[0].condition_order == ("MAN", "REF", "TLC")
    assert sequences[0].width_order == (3.0, 5.0)
    assert sequences[1].width_order == (5.0, 3.0)
    assert sequences[2].condition_order == ("MAN", "TLC", "REF")
    assert sequences[11].condition_order == ("TLC", "REF", "MAN")
    assert [s.index for s in sequences] == list(range(12))


@pytest.mark.parametrize("sequence_index", range(12))
def test_paper_schedule_matches_its_sequence(sequence_index: int) -> None:
    sequence = PAPER.sequences[sequence_index]
    trials = PAPER.schedule(sequence_index)
    assert len(trials) == 9
    assert [t.index for t in trials] == list(range(9))
    assert [t.block for t in trials] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    for block, condition in enumerate(sequence.condition_order):
        training, first, second = trials[3 * block : 3 * block + 3]
        assert {t.condition for t in (training, first, second)} == {condition}
        assert training.kind == "training" and training.lane_width == 3.0
        assert (first.kind, second.kind) == ("test", "test")
        assert (first.lane_width, second.lane_width) == sequence.width_order
        for trial in (training, first, second):
            expected = ("nasa_tlx", "nausea") + (("van_der_laan",) if condition != "MAN" else ())
            assert trial.questionnaires == expected


def test_paper_breaks_and_stop_rule() -> None:
    assert PAPER.breaks.after_each_block and PAPER.breaks.duration == 300.0
    (rule,) = PAPER.stop_rules
    assert (rule.questionnaire, rule.at_or_above) == ("nausea", 4)


def test_schedule_rejects_bad_index() -> None:
    with pytest.raises(ValueError, match="sequence_index"):
        PAPER.schedule(12)


@pytest.mark.parametrize("n_participants", [12, 24, 25])
def test_assignment_balance(n_participants: int) -> None:
    assigned = _assign(n_participants, 12)
    counts = Counter(assigned)
    low, high = n_participants // 12, -(-n_participants // 12)
    assert all(low <= counts[i] <= high for i in range(12))
    assert sum(counts.values()) == n_participants
    if n_participants == 25:
        # the 25th participant starts the third round at the lowest index
        assert assigned[-1] == 0 and counts[0] == 3
    if n_participants % 12 == 0:
        # every condition is in every block position equally often, and each width order
        # equally often, counted on the schedules themselves
        per_position = Counter()
        widths = Counter()
        for index in assigned:
            trials = PAPER.schedule(index)
            for t in trials:
                if t.kind == "training":
                    per_position[(t.block, t.condition)] += 1
            widths[tuple(t.lane_width for t in trials[1:3])] += 1
        assert set(per_position.values()) == {n_participants // 3}
        assert widths == {(3.0, 5.0): n_participants // 2, (5.0, 3.0): n_participants // 2}


def test_withdrawn_participant_is_replaced_on_the_same_sequence() -> None:
    assigned = _assign(24, 12)
    withdrawn = assigned.pop(17)  # stops counting
    replacement = assign_sequence(usage_counts(assigned, 12))
    assert replacement == withdrawn
    assigned.append(replacement)
    assert set(Counter(assigned).values()) == {2}


def test_assign_sequence_ties_lowest_and_rejects_bad_input() -> None:
    assert assign_sequence([2, 1, 1, 3]) == 1
    assert assign_sequence([0, 0]) == 0
    with pytest.raises(ValueError):
        assign_sequence([])
    with pytest.raises(ValueError):
        assign_sequence([1, -1])


def _carryover_counts(rows: list[tuple[int, ...]]) -> Counter:
    return Counter((a, b) for row in rows for a, b in itertools.pairwise(row))


@pytest.mark.parametrize("k", [2, 3, 4, 5, 6, 7])
def test_williams_square_is_balanced(k: int) -> None:
    rows = williams_square(k)
    assert len(rows) == (2 * k if k % 2 else k)
    for row in rows:
        assert sorted(row) == list(range(k))
    repeats = len(rows) // k
    for position in range(k):
        assert Counter(row[position] for row in rows) == {c: repeats for c in range(k)}
    carry = _carryover_counts(rows)
    expected = len(rows) // k  # each ordered pair a→b (a≠b) occurs equally often
    assert {pair: carry[pair] for pair in itertools.permutations(range(k), 2)} == {
        pair: expected for pair in itertools.permutations(range(k), 2)
    }


def test_cyclic_latin_square_positions() -> None:
    rows = cyclic_latin_square(4)
    for position in range(4):
        assert sorted(row[position] for row in rows) == [0, 1, 2, 3]


def test_odd_condition_design_protocol_balance(tmp_path) -> None:
    raw = yaml.safe_load((PAPER_PATH := _paper_path()).read_text())
    assert PAPER_PATH.name == "oudshoorn2018.yaml"
    raw["name"] = "five_conditions"
    raw["conditions"] = [
        {"name": n, "guidance": g}
        for n, g in [
            ("MAN", "man"),
            ("REF", "ref"),
            ("TLC", "tlc"),
            ("TLC2", "tlc"),
            ("REF2", "ref"),
        ]
    ]
    raw["counterbalancing"]["condition_order"] = "williams"
    path = tmp_path / "five.yaml"
    path.write_text(yaml.safe_dump(raw))
    protocol = load_protocol(path)
    sequences = protocol.sequences
    assert len(sequences) == 10 * 2  # 2k Williams orders for odd k, times 2 width orders
    assigned = _assign(40, len(sequences))
    assert set(Counter(assigned).values()) == {2}
    orders = [protocol.sequences[i].condition_order for i in assigned]
    names = [c["name"] for c in raw["conditions"]]
    carry = Counter((a, b) for order in orders for a, b in itertools.pairwise(order))
    assert {carry[pair] for pair in itertools.permutations(names, 2)} == {8}
    for position in range(5):
        assert set(Counter(order[position] for order in orders).values()) == {8}


def _paper_path():
    from protocols import PROTOCOL_DIR

    return PROTOCOL_DIR / "oudshoorn2018.yaml"


def test_condition_orders_full_is_permutations() -> None:
    assert condition_orders(["A", "B", "C"], "full") == list(itertools.permutations("ABC"))
    with pytest.raises(ValueError, match="unknown"):
        condition_orders(["A"], "random")


def test_load_protocol_errors(tmp_path) -> None:
    with pytest.raises(ValueError, match="no protocol"):
        load_protocol("nonexistent_protocol")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nconditions: []\n")
    with pytest.raises(ValueError, match="invalid"):
        load_protocol(bad)
    raw = yaml.safe_load(_paper_path().read_text())
    raw["block"]["trials"][1]["width_order_position"] = 5
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match="width_order_position"):
        load_protocol(path)


@pytest.mark.parametrize("road", ["../../etc/secret", "/etc/secret.yaml", "Oudshoorn", ""])
def test_a_protocol_names_a_road_never_a_path(tmp_path, road) -> None:
    raw = yaml.safe_load(_paper_path().read_text())
    raw.setdefault("trial", {})["road"] = road
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match="road"):
        load_protocol(path)
