"""Every program listed in the HPRL paper's appendix, scored on the `hprl` suite (issue 11).

The appendix of `../shared/paper/hprl_icml2023.tex` ("Synthesized Programs") lists, for each
of the ten tasks, the program LEAPS, LEAPS-ours and HPRL-PPO found ("the programs with best
rewards out of all random seeds"; HPRL-PPO's are compositions of up to five sub-programs).
Each is a test: its mean return over the suite's 10 configurations (seeds 0..9) under the
suite's rules (HPRL's code budget: 500 statement calls per sub-program, no action cap) and
under the paper text's 100-action cap, next to the number the paper's Tables 1-2 report for
that method and task (SPEC §9). The paper's numbers are means over 5 training seeds, each the
mean of training episodes on random configurations (HPRL's code has no evaluation routine,
SPEC §7), while a listing is the best seed's program scored here on fixed configurations, so
a listing may score above its table entry; the remaining differences are explained per row.

Two facts the rows rely on were checked by running HPRL's own code (its `karel_env` world
`karel_option_key2door.py` and executor `dsl/dsl_parse.py`, unmodified, outside this project):
on this suite's start states it ends every sub-program of every listing in the same state with
the same call count as the `hprl` preset (440 sub-program runs, no difference); and on its own
generator's configurations (`KarelStateGenerator(seed)`, seeds 0..9) it gives the TopOff and
CleanHouse returns quoted below.
"""

from __future__ import annotations

import pytest

from karel_lang.errors import KarelSyntaxError
from karel_lang.parser import parse_any
from karel_lang.semantics import HPRL_PAPER_ACTION_CAP
from rl.evaluate import Evaluator, resolve_task

# (task, method) -> the listing, its tokens joined by single spaces as the paper prints them.
LISTINGS = {
    ("StairClimber", "LEAPS"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( turnRight move w) WHILE c( "
        "rightIsClear c) w( turnLeft w) m)"
    ),
    ("StairClimber", "LEAPS-ours"): (
        "DEF run m( turnRight turnRight WHILE c( noMarkersPresent c) w( turnRight move w) m)"
    ),
    ("StairClimber", "HPRL-PPO"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( turnRight move turnRight move w) m)"
    ),
    ("TopOff", "LEAPS"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( move w) putMarker move WHILE c( not "
        "c( markersPresent c) c) w( move w) putMarker move WHILE c( not c( markersPresent "
        "c) c) w( move w) putMarker move turnRight turnRight turnRight turnRight "
        "turnRight turnRight turnRight turnRight m)"
    ),
    ("TopOff", "LEAPS-ours"): (
        "DEF run m( WHILE c( not c( rightIsClear c) c) w( WHILE c( not c( markersPresent "
        "c) c) w( move w) putMarker move w) WHILE c( not c( rightIsClear c) c) w( "
        "pickMarker w) m)"
    ),
    ("TopOff", "HPRL-PPO"): (
        "DEF run m( REPEAT R=5 r( move WHILE c( noMarkersPresent c) w( move w) putMarker r) m)"
    ),
    ("CleanHouse", "LEAPS"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( turnRight move move turnLeft "
        "turnRight pickMarker w) turnLeft turnRight m)"
    ),
    ("CleanHouse", "LEAPS-ours"): (
        "DEF run m( move WHILE c( noMarkersPresent c) w( turnRight move WHILE c( "
        "frontIsClear c) w( move pickMarker w) w) m)"
    ),
    ("CleanHouse", "HPRL-PPO"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( turnRight move pickMarker pickMarker "
        "w) m) DEF run m( WHILE c( noMarkersPresent c) w( turnRight move pickMarker "
        "pickMarker w) m) DEF run m( WHILE c( noMarkersPresent c) w( turnRight move "
        "pickMarker pickMarker w) m) DEF run m( WHILE c( noMarkersPresent c) w( turnRight "
        "move pickMarker pickMarker w) m)"
    ),
    ("FourCorner", "LEAPS"): (
        "DEF run m( turnRight move turnRight turnRight turnRight WHILE c( frontIsClear c) "
        "w( move w) turnRight putMarker WHILE c( frontIsClear c) w( move w) turnRight "
        "putMarker WHILE c( frontIsClear c) w( move w) turnRight putMarker WHILE c( "
        "frontIsClear c) w( move w) turnRight putMarker m)"
    ),
    ("FourCorner", "LEAPS-ours"): (
        "DEF run m( REPEAT R=5 r( WHILE c( frontIsClear c) w( move w) IFELSE c( not c( "
        "rightIsClear c) c) i( turnLeft putMarker i) ELSE e( putMarker e) r) m)"
    ),
    ("FourCorner", "HPRL-PPO"): (
        "DEF run m( move WHILE c( frontIsClear c) w( move w) putMarker turnLeft m) DEF "
        "run m( move WHILE c( frontIsClear c) w( move w) putMarker turnLeft m) DEF run m( "
        "move WHILE c( frontIsClear c) w( move w) putMarker turnLeft m) DEF run m( move "
        "WHILE c( frontIsClear c) w( move w) putMarker turnLeft m)"
    ),
    ("Maze", "LEAPS"): (
        "DEF run m( IF c( frontIsClear c) i( turnLeft i) WHILE c( noMarkersPresent c) w( "
        "turnRight move w) m)"
    ),
    ("Maze", "LEAPS-ours"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( turnRight move w) turnRight turnRight "
        "turnRight m)"
    ),
    ("Maze", "HPRL-PPO"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( turnRight move w) WHILE c( "
        "noMarkersPresent c) w( turnRight move w) m)"
    ),
    ("Harvester", "LEAPS"): (
        "DEF run m( turnLeft turnLeft pickMarker move pickMarker pickMarker move "
        "pickMarker move pickMarker move pickMarker move turnLeft pickMarker move "
        "pickMarker move pickMarker move pickMarker move turnLeft pickMarker move "
        "pickMarker move pickMarker move pickMarker move turnLeft pickMarker move "
        "pickMarker move pickMarker move m)"
    ),
    ("Harvester", "LEAPS-ours"): (
        "DEF run m( WHILE c( leftIsClear c) w( REPEAT R=4 r( pickMarker move r) turnLeft "
        "pickMarker move turnLeft pickMarker move w) turnLeft pickMarker turnLeft m)"
    ),
    ("Harvester", "HPRL-PPO"): (
        "DEF run m( REPEAT R=4 r( REPEAT R=4 r( pickMarker turnRight move pickMarker "
        "turnRight move pickMarker move pickMarker move r) turnRight pickMarker move "
        "pickMarker move pickMarker move r) m)"
    ),
    ("DoorKey", "LEAPS"): (
        "DEF run m( move turnRight putMarker pickMarker move WHILE c( leftIsClear c) w( "
        "pickMarker move w) m)"
    ),
    ("DoorKey", "LEAPS-ours"): (
        "DEF run m( WHILE c( rightIsClear c) w( turnRight pickMarker turnLeft pickMarker "
        "pickMarker pickMarker pickMarker move turnLeft move w) m)"
    ),
    ("DoorKey", "HPRL-PPO"): (
        "DEF run m( REPEAT R=4 r( REPEAT R=4 r( turnRight move pickMarker move pickMarker "
        "move r) pickMarker move r) m) DEF run m( REPEAT R=5 r( turnRight move REPEAT R=5 "
        "r( move r) move pickMarker move r) m) DEF run m( REPEAT R=4 r( REPEAT R=4 r( "
        "turnRight move REPEAT R=3 r( move pickMarker move pickMarker r) r) r) m) DEF run "
        "m( REPEAT R=4 r( REPEAT R=4 r( turnRight move pickMarker move pickMarker REPEAT "
        "R=2 r( pickMarker move pickMarker pickMarker r) r) r) m) DEF run m( REPEAT R=4 "
        "r( turnRight REPEAT R=4 r( turnRight move move pickMarker move r) move "
        "pickMarker move r) move pickMarker m)"
    ),
    ("OneStroke", "LEAPS"): (
        "DEF run m( REPEAT R=9 r( turnRight turnRight WHILE c( frontIsClear c) w( move w) "
        "turnRight WHILE c( frontIsClear c) w( move w) r) turnRight m)"
    ),
    ("OneStroke", "LEAPS-ours"): (
        "DEF run m( turnRight WHILE c( frontIsClear c) w( WHILE c( frontIsClear c) w( "
        "WHILE c( frontIsClear c) w( WHILE c( frontIsClear c) w( move w) turnRight w) "
        "turnRight w) turnRight w) turnRight m)"
    ),
    ("OneStroke", "HPRL-PPO"): (
        "DEF run m( WHILE c( frontIsClear c) w( move w) turnRight WHILE c( frontIsClear "
        "c) w( move w) turnRight WHILE c( frontIsClear c) w( move w) turnRight m) DEF run "
        "m( WHILE c( frontIsClear c) w( move w) turnRight WHILE c( frontIsClear c) w( "
        "move w) turnRight WHILE c( frontIsClear c) w( move w) turnRight m) DEF run m( "
        "WHILE c( frontIsClear c) w( move w) turnRight WHILE c( frontIsClear c) w( move "
        "w) turnRight WHILE c( frontIsClear c) w( move w) turnRight WHILE c( frontIsClear "
        "c) w( move w) turnRight m) DEF run m( WHILE c( frontIsClear c) w( move w) "
        "turnRight WHILE c( frontIsClear c) w( move w) turnRight WHILE c( frontIsClear c) "
        "w( move w) turnRight m)"
    ),
    ("Seeder", "LEAPS"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( turnRight putMarker move move w) "
        "turnRight turnRight turnRight turnRight turnRight turnRight turnRight turnRight "
        "m)"
    ),
    ("Seeder", "LEAPS-ours"): (
        "DEF run m( WHILE c( noMarkersPresent c) w( putMarker move turnRight move w) "
        "turnRight turnRight turnRight turnRight turnRight turnRight turnRight turnRight "
        "m)"
    ),
    ("Seeder", "HPRL-PPO"): (
        "DEF run m( putMarker move putMarker move putMarker move putMarker move putMarker "
        "move turnRight move m) DEF run m( putMarker move putMarker move putMarker move "
        "putMarker move putMarker move turnRight move putMarker move m) DEF run m( "
        "putMarker move putMarker move putMarker move putMarker move turnRight move "
        "putMarker move turnRight move m) DEF run m( putMarker move putMarker move "
        "putMarker move putMarker move turnRight move putMarker move turnRight move DEF "
        "run m( putMarker move putMarker move putMarker move putMarker move turnRight "
        "move putMarker move turnRight move m)"
    ),
    ("Snake", "LEAPS"): (
        "DEF run m( turnRight turnLeft pickMarker move move move WHILE c( rightIsClear c) "
        "w( turnLeft move move w) turnLeft turnLeft turnLeft turnLeft m)"
    ),
    ("Snake", "LEAPS-ours"): (
        "DEF run m( move turnRight pickMarker pickMarker WHILE c( rightIsClear c) w( "
        "turnLeft move move w) turnRight move move move m)"
    ),
    ("Snake", "HPRL-PPO"): (
        "DEF run m( move WHILE c( noMarkersPresent c) w( move move turnLeft w) move "
        "turnLeft m) DEF run m( move WHILE c( noMarkersPresent c) w( move move turnLeft "
        "w) m) DEF run m( move WHILE c( noMarkersPresent c) w( move move turnLeft w) move "
        "turnLeft m)"
    ),
}

# The Seeder HPRL-PPO listing lacks the `m)` that closes its fourth sub-program.
SEEDER_REPAIRED = LISTINGS[("Seeder", "HPRL-PPO")].replace(
    "turnRight move putMarker move turnRight move DEF",
    "turnRight move putMarker move turnRight move m) DEF",
    1,
)

# (task, method) -> (return on the hprl suite, with the paper's 100-action cap, the paper's
# number, why they differ). The paper's LEAPS numbers for the six Karel tasks come from the
# LEAPS paper, which ran its own task versions (SPEC §9): a listing there can score otherwise.
_MEAN_VS_BEST = "the paper's number is a 5-seed mean; the listing is the best seed's program"
_LEAPS_PAPER = "the paper copies LEAPS's number from the LEAPS paper (its own task versions)"
EXPECTED = {
    ("StairClimber", "LEAPS"): (1.0, 1.0, 1.00, "same"),
    ("StairClimber", "LEAPS-ours"): (1.0, 1.0, 1.00, "same"),
    ("StairClimber", "HPRL-PPO"): (1.0, 1.0, 1.00, "same"),
    ("TopOff", "LEAPS"): (0.9571428571428571, 0.9571428571428571, 0.81, _LEAPS_PAPER),
    ("TopOff", "LEAPS-ours"): (1.0, 1.0, 0.82, _MEAN_VS_BEST),
    (
        "TopOff",
        "HPRL-PPO",
    ): (
        0.8,
        0.8,
        1.00,
        # Configurations 4, 6 and 8 have a marker under the agent's start cell (HPRL's
        # generator draws bottom-row markers from column 1, with its `wall_prob` = 0.25 as
        # the probability); the listing's first `move` leaves it untopped, and HPRL's reward
        # counts correct cells from the left, so those score 3/7, 3/7 and 1/7. HPRL's own code
        # scores its own configurations 0..9 the same (1, 1, 1, 1, .43, 1, .43, 1, .14, 1):
        # the paper's 1.00 comes from its training-time evaluation on random configurations,
        # which never scored fixed ones.
        "a marker under the start cell in configurations 4, 6, 8 (HPRL's code agrees)",
    ),
    ("CleanHouse", "LEAPS"): (0.24000000000000005, 0.13999999999999999, 0.18, _LEAPS_PAPER),
    ("CleanHouse", "LEAPS-ours"): (0.26, 0.26, 0.28, _MEAN_VS_BEST),
    (
        "CleanHouse",
        "HPRL-PPO",
    ): (
        0.62,
        0.42000000000000004,
        1.00,
        # Four copies of `WHILE c( noMarkersPresent c) w( turnRight move pickMarker pickMarker
        # w)`. Under HPRL's executor a 4-statement body costs 10 counted calls per iteration
        # (6 for the chain of `stmt stmt` pairs, 1 per statement), so each sub-program stops
        # after 49 iterations (25 under the 100-action cap). HPRL's own code gives 1.00 on its
        # own 10 configurations: its CleanHouse puts garbage only in the apartment's left 13
        # columns, this suite on SPEC §3.3's 121 candidate cells (rl/tasks/hprl.py), which the
        # wall-following loop does not reach within the budget.
        "garbage placement: SPEC §3.3's candidates, not HPRL's left 13 columns (HPRL's code "
        "gives 1.00 on its own configurations)",
    ),
    ("FourCorner", "LEAPS"): (0.6, 0.6, 0.45, _LEAPS_PAPER),
    ("FourCorner", "LEAPS-ours"): (0.7, 0.7, 0.50, _MEAN_VS_BEST),
    ("FourCorner", "HPRL-PPO"): (1.0, 1.0, 1.00, "same"),
    # The three Maze listings need more than 100 actions on two configurations: 0.80 with the
    # paper's cap, 1.00 with HPRL's code budget.
    ("Maze", "LEAPS"): (1.0, 0.8, 1.00, "same (0.80 only under the paper's 100-action cap)"),
    ("Maze", "LEAPS-ours"): (1.0, 0.8, 1.00, "same (0.80 only under the paper's cap)"),
    ("Maze", "HPRL-PPO"): (1.0, 0.8, 1.00, "same (0.80 only under the paper's cap)"),
    ("Harvester", "LEAPS"): (0.41666666666666663, 0.41666666666666663, 0.45, _LEAPS_PAPER),
    ("Harvester", "LEAPS-ours"): (0.8333333333333333, 0.8333333333333333, 0.82, _MEAN_VS_BEST),
    # 133 actions pick all 36 markers: 0.75 under the paper's cap.
    ("Harvester", "HPRL-PPO"): (1.0, 0.75, 1.00, "same (0.75 only under the paper's cap)"),
    # Not checked against HPRL's code. A likely cause: DoorKey's progress here looks at the
    # configuration's key and target cells, HPRL's code at fixed cells left from an earlier
    # map (rl/tasks/hprl.py).
    ("DoorKey", "LEAPS"): (0.1, 0.1, 0.50, "unchecked; likely the progress rule (SPEC §3.1)"),
    ("DoorKey", "LEAPS-ours"): (0.25, 0.2, 0.50, "unchecked; likely the progress rule (SPEC §3.1)"),
    ("DoorKey", "HPRL-PPO"): (0.5, 0.5, 0.50, "same"),
    ("OneStroke", "LEAPS"): (0.7666666666666666, 0.7666666666666666, 0.65, _MEAN_VS_BEST),
    ("OneStroke", "LEAPS-ours"): (0.8083333333333333, 0.8083333333333333, 0.72, _MEAN_VS_BEST),
    ("OneStroke", "HPRL-PPO"): (0.8194444444444444, 0.8194444444444444, 0.80, _MEAN_VS_BEST),
    ("Seeder", "LEAPS"): (0.5555555555555555, 0.5555555555555555, 0.51, _MEAN_VS_BEST),
    ("Seeder", "LEAPS-ours"): (0.5555555555555555, 0.5555555555555555, 0.57, _MEAN_VS_BEST),
    ("Snake", "LEAPS"): (0.39999999999999997, 0.35000000000000003, 0.21, _MEAN_VS_BEST),
    ("Snake", "LEAPS-ours"): (0.39999999999999997, 0.35000000000000003, 0.25, _MEAN_VS_BEST),
    ("Snake", "HPRL-PPO"): (0.39999999999999997, 0.39999999999999997, 0.28, _MEAN_VS_BEST),
}
# Seeder HPRL-PPO: the listing as printed does not parse; repaired, it scores 0.72 against
# the paper's 0.58 (a 5-seed mean).
SEEDER_HPRL_REPAIRED = (0.7222222222222222, 0.7222222222222222, 0.58)

_TASK = {"FourCorner": "FourCorners"}  # the paper's name -> the suite's


def _returns(task: str, text: str) -> tuple[float, float]:
    name = _TASK.get(task, task)
    program = parse_any(text)
    capped = resolve_task(name, "hprl").semantics.replace(max_actions=HPRL_PAPER_ACTION_CAP)
    plain = Evaluator(name, "hprl").evaluate(program).mean_return
    with_cap = Evaluator(name, "hprl", semantics=capped).evaluate(program).mean_return
    return plain, with_cap


def test_every_listing_is_covered() -> None:
    assert len(LISTINGS) == 30
    assert set(EXPECTED) | {("Seeder", "HPRL-PPO")} == set(LISTINGS)


@pytest.mark.parametrize("key", sorted(EXPECTED), ids=lambda k: f"{k[0]}-{k[1]}")
def test_appendix_listing_return(key: tuple[str, str]) -> None:
    ours, capped, paper, why = EXPECTED[key]
    plain, with_cap = _returns(key[0], LISTINGS[key])
    assert plain == pytest.approx(ours, abs=1e-12), (key, plain, "paper", paper, why)
    assert with_cap == pytest.approx(capped, abs=1e-12), (key, with_cap)


def test_seeder_hprl_listing_as_printed_and_repaired() -> None:
    with pytest.raises(KarelSyntaxError):
        parse_any(LISTINGS[("Seeder", "HPRL-PPO")])
    assert LISTINGS[("Seeder", "HPRL-PPO")] != SEEDER_REPAIRED
    assert len(parse_any(SEEDER_REPAIRED).programs) == 5
    ours, capped, _paper = SEEDER_HPRL_REPAIRED
    assert _returns("Seeder", SEEDER_REPAIRED) == pytest.approx((ours, capped), abs=1e-12)
