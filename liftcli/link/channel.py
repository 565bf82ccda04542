"""The host's frame channel (``docs/hardware-link.md`` §3, §7 and §8): frames out with their
``seq`` and stamps, frames in through the decoder, each STATE matched to the host frame it
answers, and the link judged after every read.

Every host frame after HELLO is answered by one STATE, in order. The channel waits at most
:data:`REPLY_WAIT_S` for a frame's answer, so that it is timed on arrival; a command
(:meth:`FrameChannel.request`) is resent with the same request id until one copy is answered.
The link fails (:attr:`FrameChannel.failure`, once) when the port does, when no valid state
comes for :data:`~liftcli.link.protocol.WATCHDOG_S` although frames wait for an answer, when
more frames are lost or corrupt than the budget in :mod:`liftcli.link.stats` allows, or on an
answer no sound robot gives (:func:`~liftcli.link.answers.host_reaction`).
"""

from __future__ import annotations

import secrets
from collections.abc import Callable

from liftcli.errors import LinkError, RobotStateError
from liftcli.link import protocol as p
from liftcli.link.answers import (
    FailureKind,
    LinkFailed,
    LinkFailure,
    Reaction,
    ack_name,
    host_reaction,
    message_name,
    nonsense,
    refusal_words,
)
from liftcli.link.linkclock import LinkClock
from liftcli.link.pending import PendingFrames
from liftcli.link.port import PortLike
from liftcli.link.states import StateReader
from liftcli.link.stats import LinkCounter

REQUEST_RETRY_S = 0.025  # a command without an answer is sent again after this
REPLY_WAIT_S = 0.004  # after a frame, wait this long at most for its answer
SLOW_AFTER = 3  # answers in a row later than REPLY_WAIT_S: stop waiting for them ...
PROBE_EVERY = 10  # ... but for every tenth frame


class HelloReplies:
    """What came back to the host's HELLO: the robot's HELLO_ACK (``ack``, echoing the HELLO's
    ``nonce``), BUSY (the robot serves another host), and HELLO_ACKs echoing another nonce
    (``stale``: an earlier HELLO's, or a robot confused)."""

    def __init__(self) -> None:
        self.nonce = 0
        self.ack: p.HelloAck | None = None
        self.busy = False  # the robot answered our HELLO with BUSY
        self.stale = 0  # HELLO_ACKs echoing another nonce than ours

    def take(self, msg: p.HelloAck | p.Busy) -> None:
        if isinstance(msg, p.HelloAck):
            if msg.nonce == self.nonce:
                self.ack = msg
            else:
                self.stale += 1
        elif msg.nonce == self.nonce and self.ack is None:
            self.busy = True


class FrameChannel:
    """Frames to and from the robot at ``url``, on the link clock ``monotonic`` and the session
    clock ``clock_s`` (:class:`~liftcli.link.linkclock.LinkClock`). ``states`` holds the newest
    STATE taken; ``hello`` what answered HELLO; ``counter`` the link's figures and budget."""

    def __init__(
        self, url: str, monotonic: Callable[[], float], clock_s: Callable[[], float]
    ) -> None:
        self.url = url
        self.mono = monotonic
        self.clock = LinkClock(monotonic, clock_s)
        self.counter = LinkCounter()
        self.pending = PendingFrames(self.counter)
        self.states = StateReader(self.counter, self.clock)
        self.hello = HelloReplies()
        self.port: PortLike | None = None
        self.closed = False
        self.failure: LinkFailure | None = None
        self.refusal: int | None = None  # the code of a refused SETPOINT
        self._decoder = p.FrameDecoder()
        self._tx_seq = 0
        self._halted_at = 0  # the seq of the last DISABLE or STOP sent
        self._request_id = secrets.randbits(32)  # resent copies of a command share theirs
        self._missed_in_a_row = 0  # answers that did not come within REPLY_WAIT_S
        self._awaiting: int | None = None  # the frame whose answer we are waiting for
        self._request_from: int | None = None  # a request's first copy, while it waits
        self._request_answer: p.State | None = None  # the answer to one of its copies

    def open(self, port: PortLike) -> None:
        """Frames go over ``port`` from now on; the link clock starts."""
        self.port = port
        self.clock.restart()

    def close(self) -> None:
        self.closed = True
        if self.port is not None:
            self.port.close()
            self.port = None

    def require_port(self) -> PortLike:
        if self.closed:
            raise RobotStateError("the link was closed; make a new robot")
        if self.port is None:
            raise RobotStateError("the robot is not connected: connect() first")
        return self.port

    def next_request(self) -> int:
        """A new request id, for a command's every copy."""
        self._request_id = (self._request_id + 1) % p.SEQ_MODULO
        return self._request_id

    def heartbeat(self) -> p.Heartbeat:
        """A HEARTBEAT stamped with the session clock now: a request for a sample."""
        return p.Heartbeat(self.clock.session_us())

    # -- frames out and in ----------------------------------------------------------------

    def send(self, message: p.Message, *, watched: bool = True) -> int:
        """Write one frame, stamped with the link clock (best effort once the connection is
        lost); returns its seq."""
        port = self.require_port()
        self._tx_seq += 1
        seq = self._tx_seq
        if isinstance(message, p.Disable | p.Stop):
            self._halted_at = seq
        t_us = self.clock.stamp(seq)
        if self.lost_connection():
            return seq
        wire = p.encode(seq, t_us, message)
        now = self.mono()  # before the write: the robot may answer before it returns
        try:
            port.write(wire)
        except LinkError as exc:
            self.fail(FailureKind.CONNECTION_LOST, str(exc))
            return seq
        self.counter.on_sent()
        if not isinstance(message, p.Hello):  # HELLO is answered by HELLO_ACK, not a STATE
            self.pending.sent(seq, message_name(message), now, watched=watched)
        return seq

    def await_answer(self, seq: int) -> None:
        """Wait up to REPLY_WAIT_S after sending for the answer, so that it is timed on arrival.

        On a slow link (SLOW_AFTER answers in a row missed that window) waiting is pointless:
        take what has arrived, and wait again only for every PROBE_EVERY-th frame, to notice
        when the link is fast again. An answer read at a later call is timed then, so a slow
        link's round trip is over-estimated by up to one cycle, never under-estimated.
        """
        sent_at = self.pending.sent_at(seq)
        if sent_at is None or (self._slow() and seq % PROBE_EVERY != 0):
            self.poll(0.0)
            return
        deadline = sent_at + REPLY_WAIT_S
        self._awaiting = seq
        try:
            while True:
                self.poll(max(0.0, deadline - self.mono()))
                if seq not in self.pending:
                    self._missed_in_a_row = 0
                    return
                if self.failure is not None:
                    return
                if self.mono() >= deadline:
                    self._missed_in_a_row += 1
                    return
        finally:
            self._awaiting = None

    def _slow(self) -> bool:
        return self._missed_in_a_row >= SLOW_AFTER

    def poll(self, timeout_s: float) -> None:
        """Take in what has arrived (waiting up to ``timeout_s``), then judge the link."""
        port = self.port
        if port is None:
            return
        if not self.lost_connection():
            try:
                data = port.read(timeout_s)
            except LinkError as exc:
                self.fail(FailureKind.CONNECTION_LOST, str(exc))
                data = b""
            if data:
                corrupt_before = self._decoder.corrupt
                frames = self._decoder.feed(data)
                now = self.mono()
                if self._decoder.corrupt > corrupt_before:
                    self.counter.on_corrupt(self._decoder.corrupt - corrupt_before)
                for frame in frames:
                    self.counter.on_received()
                    self._on_frame(frame, now)
        self._judge(self.mono())

    def _on_frame(self, frame: p.Frame, now: float) -> None:
        msg = frame.message
        if isinstance(msg, p.State):
            self._on_state(msg, frame.seq, frame.t_us, now)
        elif isinstance(msg, p.HelloAck | p.Busy):
            self.hello.take(msg)
        # else: a frame type the host does not expect: counted, ignored

    def _on_state(self, msg: p.State, rx_seq: int, t_us: int, now: float) -> None:
        """A STATE: the answer to the host frame its ``ack_seq`` names, judged by its code,
        and the robot's newest state (unless a later one was taken already)."""
        if not self.states.in_order(rx_seq):
            return
        answered = self._tx_seq - ((self._tx_seq - msg.ack_seq) % p.SEQ_MODULO)
        if self.hello.ack is not None:
            # An answer to a host frame counted unanswered already (a later frame's answer came
            # first: the robot received the two out of order) is still the robot's newest
            # state, but the frame's name went with its count: a SETPOINT's refusal in it is
            # not judged as one (the later frame's answer, and this state's mode and fault,
            # say what the robot does now).
            self._judge_answer(msg, self.pending.name_of(answered), answered)
        if self._request_from is not None and answered >= self._request_from:
            self._request_answer = msg
        # Timed only when we were reading as it came (the frame we wait for), or on a slow
        # link, where any answer's time is an upper bound; else it sat unread a while.
        timed = answered == self._awaiting or self._slow()
        sent_at = self.pending.answered(answered, now)
        if sent_at is not None:
            self.counter.on_answered(now - sent_at if timed else None)
        self.states.take(msg, answered, t_us)

    def _judge_answer(self, state: p.State, answered: str, seq: int) -> None:
        """An answer code judged as §4.6's table says (:func:`host_reaction`): an answer no
        sound robot gives to that frame fails the link; a refused SETPOINT fails it too (the
        lift is not carried out: a protective stop follows), unless the host sent a DISABLE or
        STOP after it: the robot may have received that first (the two reordered on their way)
        and rightly refused the setpoint behind it. A refused command is its request's to
        judge (TARE, ENABLE, PLAN)."""
        code = state.ack_result
        reaction = host_reaction(answered, code)
        if reaction is Reaction.STOP:
            if seq < self._halted_at:
                return
            if self.refusal is None and self.failure is None:
                self.refusal = code
                self.fail(
                    FailureKind.REFUSED,
                    f"the robot refused SETPOINT {seq} with {ack_name(code)} "
                    f"({refusal_words(code, state.fault)})",
                )
        elif reaction is Reaction.LINK_FAILS:
            self.fail(FailureKind.NONSENSE, nonsense(answered, code))

    # -- the link's judgement -------------------------------------------------------------

    def _judge(self, now: float) -> None:
        self.pending.expire(now)
        if self.failure is not None:
            return
        silent_s = self.pending.silent_s(now)
        if silent_s is not None:
            self.fail(
                FailureKind.SILENT, f"no valid state from the robot for {silent_s * 1e3:.0f} ms"
            )
            return
        problem = self.counter.budget_problem()
        if problem is not None:
            self.fail(FailureKind.BUDGET, problem)

    def fail(self, kind: FailureKind, text: str) -> None:
        if self.failure is None:
            self.failure = LinkFailure(kind, text)

    def lost_connection(self) -> bool:
        return self.failure is not None and self.failure.kind is FailureKind.CONNECTION_LOST

    def health(self) -> str | None:
        """None while the link is sound; else why it is not (a protective stop follows)."""
        if self.port is not None and self.failure is None:
            self.poll(0.0)
        return None if self.failure is None else f"link: {self.failure}"

    # -- requests -------------------------------------------------------------------------

    def request(
        self,
        message: p.Message,
        name: str,
        *,
        retry_s: float = REQUEST_RETRY_S,
        patience_s: float = p.WATCHDOG_S,
    ) -> p.State:
        """Send a command and wait for its answer, sending it again (commands are idempotent)
        every :data:`REQUEST_RETRY_S` until one attempt is answered or a watchdog period has
        passed without any answer."""
        self.require_port()
        self._request_from, self._request_answer = self._tx_seq + 1, None
        try:
            return self._await_request(message, name, retry_s, patience_s)
        finally:
            self._request_from, self._request_answer = None, None

    def _await_request(
        self, message: p.Message, name: str, retry_s: float, patience_s: float
    ) -> p.State:
        """:meth:`request`'s loop: the answer is the newest STATE that answers one of the
        request's copies (a STATE answering an earlier frame, reordered, is not its answer)."""
        give_up = self.mono() + patience_s
        while True:
            self.send(message, watched=patience_s <= p.WATCHDOG_S)
            retry = min(give_up, self.mono() + retry_s)
            while self._request_answer is None and self.failure is None:
                left = retry - self.mono()
                if left <= 0:
                    break
                self.poll(left)
            if self.failure is not None:
                garbled = "" if self.lost_connection() else self.garbled()
                raise LinkFailed(f"{self.url}: {self.failure}{garbled}", self.failure.kind)
            if self._request_answer is not None:
                return self._request_answer
            if self.mono() >= give_up:
                raise LinkError(
                    f"{self.url}: the robot did not answer {name} within "
                    f"{patience_s * 1000:.0f} ms{self.garbled()}"
                )

    def garbled(self) -> str:
        """What came instead of a valid answer, for an error message; empty when nothing did."""
        parts = []
        corrupt = self._decoder.corrupt
        if corrupt:
            last = self._decoder.last_error
            parts.append(
                f"{corrupt} malformed frame{'s' if corrupt > 1 else ''} received"
                + (f", the last: {last}" if last is not None else "")
            )
        if self.hello.stale:
            n = self.hello.stale
            parts.append(f"{n} HELLO_ACK{'s' if n > 1 else ''} with another nonce than the HELLO's")
        return f" ({'; '.join(parts)})" if parts else ""
