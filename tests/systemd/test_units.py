import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

SYSTEMD_DIR = Path(__file__).resolve().parents[2] / "systemd"
UNITS = ("monospheres.service", "monospheres-vio.service")
INSTALLED_EXECUTABLE = "/opt/monospheres/.venv/bin/monospheres"
ENV_FILE = "/etc/monospheres/monospheres.env"


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> every value in order (systemd keys may repeat; an empty value resets a list)."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        assert current is not None, f"line {number}: key outside a section"
        assert "=" in line, f"line {number}: not KEY=VALUE: {line!r}"
        assert not line.endswith("\\"), f"line {number}: continuation lines are not used"
        key, value = (s.strip() for s in line.split("=", 1))
        current.setdefault(key, []).append(value)
    return sections


def unit(name: str) -> dict[str, dict[str, list[str]]]:
    return parse_unit((SYSTEMD_DIR / name).read_text())


def last(section: dict[str, list[str]], key: str) -> str:
    assert key in section, f"{key}= missing"
    return section[key][-1]


def seconds(value: str) -> float:
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*(ms|s|min)?", value)
    assert m, f"unexpected time span {value!r}"
    return float(m[1]) * {"ms": 1e-3, "s": 1.0, "min": 60.0, None: 1.0}[m[2]]


def env_file() -> dict[str, str]:
    out = {}
    for line in (SYSTEMD_DIR / "monospheres.env").read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            key, sep, value = line.partition("=")
            assert sep and re.fullmatch(r"[A-Z_][A-Z0-9_]*", key), line
            out[key] = value
    return out


@pytest.mark.parametrize("name", UNITS)
def test_unit_is_a_notify_service_with_a_watchdog_and_restart(name):
    s = unit(name)["Service"]
    assert last(s, "Type") == "notify"
    assert last(s, "NotifyAccess") == "main"  # worker processes inherit NOTIFY_SOCKET but must not ping
    assert 0 < seconds(last(s, "WatchdogSec")) <= 10
    assert last(s, "Restart") == "on-failure"
    assert seconds(last(s, "RestartSec")) > 0
    assert last(unit(name)["Install"], "WantedBy") == "multi-user.target"


@pytest.mark.parametrize("name", UNITS)
def test_unit_runs_as_a_dedicated_user_with_a_state_directory(name):
    s = unit(name)["Service"]
    assert last(s, "User") == "monospheres" and last(s, "Group") == "monospheres"
    assert last(s, "StateDirectory") == "monospheres"
    assert last(s, "LogsDirectory") == "monospheres"
    assert "DynamicUser" not in s


@pytest.mark.parametrize("name", UNITS)
def test_unit_is_hardened(name):
    s = unit(name)["Service"]
    required = {
        "NoNewPrivileges": "yes",
        "ProtectSystem": "strict",
        "ProtectHome": "yes",
        "PrivateTmp": "yes",
        "ProtectKernelTunables": "yes",
        "ProtectKernelModules": "yes",
        "ProtectKernelLogs": "yes",
        "ProtectControlGroups": "yes",
        "ProtectClock": "yes",
        "RestrictNamespaces": "yes",
        "RestrictRealtime": "yes",
        "RestrictSUIDSGID": "yes",
        "LockPersonality": "yes",
        "SystemCallArchitectures": "native",
        "CapabilityBoundingSet": "",
        "AmbientCapabilities": "",
    }
    assert {k: last(s, k) for k in required} == required
    families = set(last(s, "RestrictAddressFamilies").split())
    assert families <= {"AF_UNIX", "AF_INET", "AF_INET6", "AF_NETLINK"} and "AF_UNIX" in families
    assert "@system-service" in s["SystemCallFilter"]
    assert s.get("PrivateDevices") == ["yes"] or last(s, "DevicePolicy") == "closed"


@pytest.mark.parametrize("name", UNITS)
def test_unit_takes_its_config_path_from_the_environment_file(name):
    s = unit(name)["Service"]
    assert s["EnvironmentFile"] == [ENV_FILE]
    argv = shlex.split(last(s, "ExecStart"))
    assert argv[0] == INSTALLED_EXECUTABLE
    assert argv[argv.index("--config") + 1] == "${MONOSPHERES_CONFIG}"
    referenced = set(re.findall(r"\$\{?([A-Z_][A-Z0-9_]*)\}?", last(s, "ExecStart")))
    assert referenced and referenced <= set(env_file())


def test_environment_file_example():
    env = env_file()
    assert env["MONOSPHERES_CONFIG"].startswith("/etc/monospheres/")
    assert env["OPENBLAS_NUM_THREADS"] == "1"


def test_daemon_starts_after_the_vio_adapter_without_depending_on_it():
    daemon, vio = unit("monospheres.service")["Unit"], unit("monospheres-vio.service")["Unit"]
    assert "monospheres-vio.service" in last(daemon, "After").split()
    assert "monospheres-vio.service" in last(daemon, "Wants").split()
    assert "Requires" not in daemon and "BindsTo" not in daemon  # an adapter restart must not stop the daemon
    assert "monospheres.service" in last(vio, "Before").split()


def verifiable_copies(tmp_path: Path) -> list[Path]:
    """The units with the install path swapped for this checkout's executable (verify checks it exists)."""
    here = Path(sys.executable).with_name("monospheres")
    executable = here if here.exists() else Path(sys.executable)
    out = []
    for name in UNITS:
        copy = tmp_path / name
        copy.write_text((SYSTEMD_DIR / name).read_text().replace(INSTALLED_EXECUTABLE, str(executable)))
        out.append(copy)
    return out


needs_systemd_analyze = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="systemd-analyze not installed (Debian/Ubuntu: apt-get install -y systemd)",
)


@needs_systemd_analyze
def test_systemd_analyze_verify(tmp_path: Path):
    result = subprocess.run(
        ["systemd-analyze", "verify", *map(str, verifiable_copies(tmp_path))],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stderr.strip() == "", result.stderr  # warnings (unknown keys, bad values) go to stderr


@needs_systemd_analyze
def test_systemd_analyze_security_exposure_is_low(tmp_path: Path):
    for copy in verifiable_copies(tmp_path):
        result = subprocess.run(
            ["systemd-analyze", "security", "--offline=true", "--no-pager", str(copy)],
            capture_output=True, text=True, timeout=60,
        )
        m = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", result.stdout)
        assert m, result.stdout + result.stderr
        assert float(m[1]) <= 2.5, f"{copy.name}: exposure {m[1]}\n{result.stdout}"


@pytest.mark.skipif(shutil.which("systemd-sysusers") is None, reason="systemd-sysusers not installed")
def test_sysusers_entry_creates_the_service_user(tmp_path: Path):
    (tmp_path / "etc").mkdir()
    result = subprocess.run(
        ["systemd-sysusers", "--dry-run", f"--root={tmp_path}", str(SYSTEMD_DIR / "monospheres.sysusers")],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert "Creating user 'monospheres'" in result.stdout + result.stderr
