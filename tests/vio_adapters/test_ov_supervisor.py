import logging
import os
import sys
import time

from vio_adapters.options import SupervisorOptions
from vio_adapters.supervisor import Backoff, ChildSpec, Supervisor


def test_backoff_doubles_to_the_maximum_and_resets_after_a_long_run():
    b = Backoff(1.0, 8.0)
    assert [b.after_exit(0.1) for _ in range(5)] == [1.0, 2.0, 4.0, 8.0, 8.0]
    assert b.after_exit(9.0) == 1.0


def test_crashing_child_is_restarted_with_backoff_and_its_output_logged(caplog):
    crash = ChildSpec("crasher", (sys.executable, "-c", "print('child says hi'); raise SystemExit(3)"))
    sup = Supervisor([crash], SupervisorOptions(restart_delay=0.5, max_restart_delay=10.0))
    with caplog.at_level(logging.INFO):
        sup.poll(0.0)
        first = sup.pids["crasher"]
        deadline = time.monotonic() + 10
        while sup.pids and time.monotonic() < deadline:
            time.sleep(0.05)
            sup.poll(0.1)  # the exit is seen; the restart is due at 0.6
    assert "child says hi" in caplog.text
    assert "exited with code 3; restarting in 0.5 s" in caplog.text
    assert sup.pids == {}
    sup.poll(0.7)
    assert sup.pids["crasher"] != first
    sup.stop()


def test_stop_ends_a_running_child_by_pid():
    spec = ChildSpec("sleeper", (sys.executable, "-c", "import time; time.sleep(60)"))
    sup = Supervisor([spec], SupervisorOptions(stop_timeout=5.0))
    sup.poll(0.0)
    pid = sup.pids["sleeper"]
    sup.stop()
    assert sup.pids == {}
    try:
        os.kill(pid, 0)
        alive = True
    except ProcessLookupError:
        alive = False
    assert not alive


def test_missing_program_is_retried_not_raised(caplog):
    sup = Supervisor([ChildSpec("ghost", ("/nonexistent/openvins",))], SupervisorOptions(restart_delay=1.0))
    sup.poll(0.0)
    assert sup.pids == {} and "cannot start ghost" in caplog.text
    sup.stop()


def test_from_options_starts_only_configured_commands():
    sup = Supervisor.from_options(SupervisorOptions(bridge_command=("zenoh-bridge-ros2dds", "-c", "b.json5")))
    assert [c.spec.name for c in sup._children] == ["zenoh-bridge"]
