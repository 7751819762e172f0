"""The simulator's clock as a skill's active object follows it: real sessions, no simulator."""

import logging
import threading

from ad_arch.clock import SimTimeClock
from schemas import encode
from schemas.robot import SimClock


class Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []
        self.arrived = threading.Event()

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())
        self.arrived.set()


def test_a_bad_clock_sample_is_logged_and_the_clock_keeps_its_time(system):
    session, key = system.client.session, system.keys.sim_clock()
    clock = SimTimeClock(session, system.keys)
    records = Records()
    logging.getLogger("ad.clock").addHandler(records)
    try:
        session.put(key, encode(SimClock(time=1.5, real_time_factor=1.0)))
        give_up = threading.Event()
        timer = threading.Timer(5.0, give_up.set)  # a bound on the wait, not a synchronisation
        timer.start()
        try:
            assert clock.wait_until(1.5, give_up), "the clock never reached the published time"
        finally:
            timer.cancel()
        session.put(key, b"\xc1")
        assert records.arrived.wait(5.0), "the bad sample was dropped without a word"
        assert "sim clock sample" in records.messages[0] and "stays at 1.500 s" in records.messages[0]
        assert clock.now() == 1.5
    finally:
        logging.getLogger("ad.clock").removeHandler(records)
        clock.close()
