"""The examples at the end of every ``--help`` page: one table, applied to the app in ``app.py``.

Every example is a command line that works as written from a clone's root on the bundled data:
the profiles ``demo`` and ``subject1``..``subject3`` in ``profiles/``, the paper's comfort forces
in ``examples/forces/``, the derived cohort ``liftcli/data/cohort.csv``, and the files that
other examples write (``logs/demo/lift.mcap``, ``subject1.csv``, ...; each page that reads one
says where it comes from). ``tests/test_cli_help.py`` parses every example against the CLI and
runs those with no ``needs`` for real; a command without examples fails that test by name.
"""

from __future__ import annotations

from typing import NamedTuple


class Example(NamedTuple):
    line: str  # the command line, as typed (starts with "liftcli")
    what: str  # what it does, one or two sentences
    exit_code: int = 0  # what it exits with on the bundled data (3: a protective stop)
    needs: str = ""  # why the test only parses it: what it needs that a test does not have


# Files that one example writes and others read (WRITTEN_BY names the example).
RECORDING = "logs/demo/lift.mcap"
PLANNED = "demo.csv"
MEASURED = "subject1.csv"
PREDICTED = "subject1-model.csv"

RECORD = Example(
    f"liftcli session run demo --robot mock --speed max --out {RECORDING}",
    "Lift the demo person on the mock robot on a simulated clock (no waiting) and record it "
    f"to {RECORDING}; without --out it goes to logs/demo/<UTC time>-<session id>.mcap. A "
    "recording is never overwritten: give a new name the next time. On a terminal it then "
    "asks how the lift felt (Enter gives the answer in brackets).",
)
PLAN_DEMO = Example(
    f"liftcli trajectory generate demo --out {PLANNED}",
    "The demo person's planned lift on the force model's forces, as CSV (.json for JSON).",
)
PLAN_MEASURED = Example(
    f"liftcli trajectory generate subject1 --forces examples/forces/subject1.csv --out {MEASURED}",
    "Subject 1's lift on the comfort forces the paper measured (its Table 5), as CSV.",
)
PLAN_PREDICTED = Example(
    f"liftcli trajectory generate subject1 --out {PREDICTED}",
    "The same person's lift on the force model's forces instead.",
)
PREVIEW = Example(
    "liftcli trajectory preview subject1 --forces examples/forces/subject1.csv",
    "Subject 1's keyframes (x, y, alpha and the compensation at C0-C4) and a plot of the lift "
    "in the terminal, with the verdict a session would give it.",
)
REVIEW = Example(
    f"liftcli review {RECORDING}",
    "Per lift phase: peak and mean of each force and axis, the tracking error and the time "
    "above each limit of the recorded lift.",
)
COMPARE = Example(
    f"liftcli review compare {PREDICTED} {MEASURED}",
    "The lift on the model's forces against the lift on the measured ones: A minus B per axis "
    "and the paper's average deviation.",
)
EMULATOR = "socket://127.0.0.1:5757"
SERVES = "a terminal of its own: it serves until Ctrl-C"
NEEDS_ROBOT = f"a robot on the port; 'liftcli robot emulate' serves one at {EMULATOR}"

# Each file an example reads that the bundled data does not hold, and the example that writes it.
WRITTEN_BY = {
    RECORDING: RECORD,
    PLANNED: PLAN_DEMO,
    MEASURED: PLAN_MEASURED,
    PREDICTED: PLAN_PREDICTED,
}

# command path (the words after "liftcli"; "" is liftcli itself) -> its examples, 1 or 2
EXAMPLES: dict[str, tuple[Example, ...]] = {
    "": (
        Example(
            "liftcli session run demo --robot mock --speed max",
            "Lift the bundled demo person (1740 mm, 70 kg) on the mock robot and record it "
            "under logs/demo/; drop --speed max to watch it at the pace of the clock.",
        ),
        PREVIEW,
    ),
    "profile": (
        Example("liftcli profile list", "The bundled profiles: demo and the paper's subject1-3."),
        Example(
            "liftcli profile create p01 --height-mm 1700 --weight-kg 65",
            "Write profiles/p01.toml for a person of 1700 mm and 65 kg.",
        ),
    ),
    "profile create": (
        Example(
            "liftcli profile create p01 --height-mm 1700 --weight-kg 65",
            "Write profiles/p01.toml for a person of 1700 mm and 65 kg.",
        ),
        Example(
            "liftcli profile create p01 --height-mm 1705 --weight-kg 66.5 --sex female --force",
            "Write it again with new measurements (an existing profile is replaced only with "
            "--force).",
        ),
    ),
    "profile list": (
        Example("liftcli profile list", "A table of the profiles in ./profiles."),
        Example(
            "liftcli profile list --profiles-dir profiles --json",
            "The profiles of a named folder as JSON, one object per profile.",
        ),
    ),
    "profile show": (
        Example(
            "liftcli profile show demo",
            "The demo person and the body model derived from the height and weight.",
        ),
        Example("liftcli profile show subject3 --json", "The paper's subject 3 as JSON."),
    ),
    "review history": (
        Example(
            "liftcli review history demo",
            "The demo person's lifts under logs/demo, oldest first: outcome, rating, the "
            "planned forces at C0-C4 and where they came from, what changed from the lift "
            "before, and a plot of the overall rating and the chest force per phase.",
        ),
        Example("liftcli review history demo --json", "The same as JSON, with stable keys."),
    ),
    "logs comfort": (
        Example(
            f"liftcli logs comfort {RECORDING}",
            "Write the recording's rating for Foxglove to logs/demo/lift.comfort.mcap (open "
            "both files together); review rate writes it too.",
            needs="a rated recording (liftcli review rate ... first)",
        ),
    ),
    "profile tune": (
        Example(
            "liftcli profile tune demo",
            "Propose the demo person's next forces from their rated lifts (rate one with "
            "liftcli review rate); nothing rated: nothing to tune.",
        ),
        Example(
            "liftcli profile tune demo --accept --by nurse-a",
            "Store the proposal as demo's personal forces; their next lifts use them "
            "(--forces model goes back).",
            needs="changes the bundled profile's comfort log",
        ),
    ),
    "profile validate": (
        Example(
            "liftcli profile validate profiles/subject1.toml",
            "Check one profile file; exit 2 with the reason when it is not valid.",
        ),
    ),
    "model": (
        Example("liftcli model predict demo", "The demo person's comfort forces at C0-C4."),
        Example("liftcli model info", "The shipped model: what it was trained on, its errors."),
    ),
    "model train": (
        Example(
            "liftcli model train liftcli/data/cohort.csv --out mymodel",
            "Train an ensemble on the bundled derived cohort into mymodel/model.json; "
            "--model mymodel then selects it in predict, evaluate, generate and session run.",
            needs="torch (pip install 'liftcli[model]') and minutes of training",
        ),
        Example(
            "liftcli model train liftcli/data/cohort.csv --tuned profiles --hold-out 2 "
            "--out clinic-model",
            "Train on the derived cohort and on every person in profiles/ with an accepted "
            "tuning (profile tune ID --accept), two of them held out for model evaluate "
            "--tuned; derived rows weigh 0.5 of a tuned person's (--derived-weight).",
            needs="torch (pip install 'liftcli[model]') and tuned people in profiles/",
        ),
    ),
    "model evaluate": (
        Example(
            "liftcli model evaluate liftcli/data/cohort.csv",
            "The shipped model's errors on every subject of the bundled cohort.",
        ),
        Example(
            "liftcli model evaluate liftcli/data/cohort.csv --tuned profiles --model clinic-model",
            "How far clinic-model's first lift is from each tuned person it was not trained on "
            "(the paper's Table 7 deviation of chest and armpit forces), against the shipped "
            "model it replaces (--against DIR for another).",
            needs="a model trained with --tuned --hold-out (model train's example) and tuned "
            "people in profiles/",
        ),
    ),
    "model info": (
        Example("liftcli model info", "Id, versions, network, training cohort and errors."),
        Example(
            "liftcli model info --json",
            "The same as JSON, with the height and weight ranges the model was trained on.",
        ),
    ),
    "model predict": (
        Example(
            "liftcli model predict demo",
            "The demo person's comfort forces at C0-C4, with the ensemble's spread.",
        ),
        Example(
            "liftcli model predict --height-mm 1700 --weight-kg 65 --json",
            "A person without a profile, as JSON.",
        ),
    ),
    "trajectory": (PLAN_DEMO, PREVIEW),
    "trajectory generate": (PLAN_MEASURED, PLAN_PREDICTED),
    "trajectory preview": (
        PREVIEW,
        Example(
            "liftcli trajectory preview demo --viewer meshcat --out demo.html",
            "The planned lift as a 3-D animation on one self-contained page that plays "
            "offline (--viewer rerun --out demo.rrd for rerun).",
        ),
    ),
    "trajectory envelope": (
        Example(
            "liftcli trajectory envelope --height-mm 1650:1820 --weight-kg 58:83",
            "Axis ranges, speeds and forces over 5 x 5 people across the force model's "
            "training range, and the people a session would refuse.",
        ),
        Example(
            "liftcli trajectory envelope --height-mm 1550:1900 --weight-kg 45:100 --steps 3 "
            "--out envelope.csv",
            "A wider grid of 3 x 3 people, every cell written to envelope.csv (with a warning: "
            "most of them lie outside the model's training range, their forces extrapolated).",
        ),
    ),
    "session": (
        Example(
            "liftcli session run demo --robot mock",
            "Lift the demo person on the mock robot in real time (26 s), with the live "
            "panel, and record it under logs/demo/.",
            needs="26 s of real time",
        ),
        Example(
            f"liftcli session run demo --robot link --port {EMULATOR}",
            "The same lift on a robot over the hardware link (here the emulated one).",
            needs=NEEDS_ROBOT,
        ),
    ),
    "session run": (
        RECORD,
        Example(
            f"liftcli session run demo --robot link --port {EMULATOR} --lower",
            "Put the demo person down on the emulated robot (`liftcli robot emulate` in a "
            "second terminal): the approach, the operator's go (Enter), then the lowering.",
            needs=NEEDS_ROBOT,
        ),
    ),
    "replay": (
        Example(
            f"liftcli replay {RECORDING}",
            "The recorded lift in the rerun viewer: the 3-D figure, setpoint against measured, "
            "the forces and the events on the session's timeline.",
            needs="a display for the rerun viewer",
        ),
        Example(
            f"liftcli replay {RECORDING} --viewer meshcat --out lift.html",
            "The same as one self-contained page that plays offline.",
        ),
    ),
    "review": (REVIEW, COMPARE),
    "review session": (
        REVIEW,
        Example(
            f"liftcli review {RECORDING} --reference {PLANNED} --json",
            "The same as JSON, with the paper's average deviation of the recorded lift from "
            "the planned one.",
        ),
    ),
    "review compare": (COMPARE,),
    "review rate": (
        Example(
            f"liftcli review rate {RECORDING} --overall 7 --chest C1-C2=less,C3-C4=more "
            "--by nurse-a",
            "Record how the recorded lift felt to the demo person: 7 of 10, less force on the "
            "chest while rising, more while being put on the saddle, the armpits right "
            "throughout; appended to profiles/demo.comfort.jsonl, tied to the recording by "
            "its SHA-256 (the recording is not touched).",
        ),
        Example(
            f'liftcli review rate {RECORDING} --overall 8 --armpit all=less --note "asked again"',
            "Correct it: a new entry that supersedes the earlier rating of the same recording, "
            "which stays in the log.",
        ),
    ),
    "logs": (
        Example("liftcli logs list", "The recorded sessions under ./logs."),
        Example(
            f"liftcli logs info {RECORDING}",
            "One recording: profile, robot, outcome, loop timing, topics and events.",
        ),
    ),
    "logs list": (
        Example(
            "liftcli logs list", "The recorded sessions under ./logs: profile, start, outcome."
        ),
        Example("liftcli logs list logs/demo", "Only the demo person's sessions."),
    ),
    "logs info": (
        Example(
            f"liftcli logs info {RECORDING}",
            "Profile, robot, outcome, loop timing, topics and events of one recording; a "
            "truncated one is named with the command that recovers it.",
        ),
    ),
    "logs recover": (
        Example(
            f"liftcli logs recover {RECORDING} --out logs/demo/lift.fixed.mcap --force",
            "Rewrite a recording (one cut short by a crash, here a complete one) as a complete, "
            "indexed file; --force replaces an earlier recovered file, never a recording.",
        ),
    ),
    "robot": (
        Example(
            "liftcli robot emulate --listen tcp://127.0.0.1:5757",
            "An emulated robot on loopback (the mock's physics behind the wire protocol).",
            needs=SERVES,
        ),
        Example(
            f"liftcli robot check --port {EMULATOR}",
            "Handshake with it, read its sensors and judge it as a session would.",
            needs=NEEDS_ROBOT,
        ),
    ),
    "robot check": (
        Example(
            "liftcli robot check --port sim://emulator",
            "Handshake, sensors, limits and link quality of the emulated robot (in this "
            "process, over a simulated serial line in simulated time); exit 2 when a lift "
            "could not run on it.",
        ),
        Example(
            "liftcli robot check --port /dev/ttyUSB0@921600 --duration 5 --json",
            "A robot on a serial port, read for 5 s, the report as JSON.",
            needs="a robot on /dev/ttyUSB0",
        ),
    ),
    "robot conformance": (
        Example(
            "liftcli robot conformance --port sim://emulator",
            "Run the firmware conformance sequence (vectors, handshake, answer codes, watchdog, "
            "stop) against the emulated robot in this process, in simulated time: pass or fail "
            "per clause, exit 2 on a failure.",
        ),
        Example(
            "liftcli robot conformance --port /dev/ttyUSB0@921600 --json",
            "The same against a robot on a serial port, the clauses as JSON.",
            needs="a robot on /dev/ttyUSB0",
        ),
    ),
    "robot simulate": (
        Example(
            "liftcli robot simulate --seed 7 --seeds 1",
            "Run seed 7's fault schedule (a transfer and its faults, in simulated time) and "
            "show what it did and which invariants held: the replay a failure names.",
        ),
        Example(
            "liftcli robot simulate --seeds 200 --workers 2 --json",
            "Run 200 seeded schedules on two processes; the figures and any broken invariant "
            "(with its seed and replay command) as JSON, exit 2 if one broke.",
            needs="about two minutes of CPU",
        ),
    ),
    "robot emulate": (
        Example(
            "liftcli robot emulate --listen tcp://127.0.0.1:5757",
            f"Serve the emulated robot until Ctrl-C; a session reaches it at --port {EMULATOR}.",
            needs=SERVES,
        ),
        Example(
            "liftcli robot emulate --fault drop:0.05 --fault disconnect@12",
            "The same with 5 % of frames lost and the link cut at t = 12 s.",
            needs=SERVES,
        ),
    ),
}

DESCRIPTION_WIDTH = 70  # the help is 78 columns; descriptions start at column 8


def epilog(path: str) -> str | None:
    """The "Examples" section of one command's help (None: the table has none for it).

    One paragraph marked with click's no-rewrap marker, so the lines stay as written; the
    help is plain text (no rich markup), so ``[...]`` in an example is shown as typed."""
    examples = EXAMPLES.get(path)
    if not examples:
        return None
    lines = ["\b", "Examples:"]
    notes: list[str] = []
    for example in examples:
        lines.append(f"  {example.line}")
        what = example.what
        if example.needs:
            what += f" Needs {example.needs}."
        lines += _wrap(what, DESCRIPTION_WIDTH, "      ")
        for name, writer in WRITTEN_BY.items():
            if name in example.line.split() and writer != example and name not in notes:
                notes.append(name)
    for name in notes:  # where a file the examples read comes from (the line kept whole)
        lines += [f"  {name} is written by", f"    {WRITTEN_BY[name].line}"]
    return "\n".join(lines)


def _wrap(text: str, width: int, indent: str) -> list[str]:
    """Greedy word wrap (every command pays for the help's examples at start-up: this is a
    tenth of textwrap's cost)."""
    lines: list[str] = []
    line = ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            lines.append(indent + line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return [*lines, indent + line] if line else lines
