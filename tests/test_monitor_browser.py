"""The monitor in a real browser: Debian's chromium driven through chromedriver (Selenium).

One demo for the whole module, as a lab would run it, each part a process of its own: ``hgs
emulate`` (the emulated steering unit and simulator) and ``hgs run`` on one CAN bus (a socketcand
hub, :mod:`canhub`: the kernel here has no vcan), the run streaming telemetry to ``hgs monitor``,
the control port signed. The test is one more node on the bus, an observer that keeps the
runtime's status and command frames. The browser is headless, offline (no network features),
with a fresh profile. What it shows: the page loads from the monitor alone, the charts update, the
banner turns red on a fault injected into the emulator (``--inject crc@…``: the unit's frames with
a wrong CRC) as the runtime's status frames report it, and the reset button clears it; the disable
button switches guidance off in the runtime (seen in its status frames, STANDBY, and its command
frames, Enable 0) and the enable button on again; the mark button makes the runtime log a trial
mark; a finished trial plays back with its time slider; a read-only monitor has no controls and
refuses them; a monitor bound to a non-loopback address refuses a request without its token. It
prints the update latency from cycle to pixels (p99) and the monitor's CPU use, and saves
screenshots in build/monitor/.

Without chromium, chromedriver or Selenium the module is skipped with one line (tools/browser-setup
installs the first two where it can).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import cantools
import pytest

from canhub import HubProcess, Observer, realtime
from webkit import http

ROOT = Path(__file__).resolve().parent.parent
SHOTS = ROOT / "build" / "monitor"
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"

try:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
except ImportError:  # pragma: no cover - the lock installs it
    webdriver = None

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(webdriver is None or not (os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)),
                       reason="no browser: /usr/bin/chromium and /usr/bin/chromedriver are needed (tools/browser-setup)"),
]

HGS = [sys.executable, "-m", "hgs_runtime.cli"]
DBC = cantools.database.load_file(str(ROOT / "dbc" / "hgs_eps.dbc"))
STATUS, COMMAND = DBC.get_message_by_name("HGS_Status"), DBC.get_message_by_name("HGS_TorqueCommand")
# the fault injected into the emulator: its steering-unit frames with a wrong CRC from FAULT_AT_S of
# its own time on, for FAULT_FOR_S; late enough for the page to have shown the guidance on first
FAULT_AT_S, FAULT_FOR_S = 30.0, 1.0
BROWSER_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", "--window-size=1500,1250")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_monitor(*args: str) -> tuple[subprocess.Popen, str, list[str]]:
    """``hgs monitor ARGS`` on any free HTTP port: the process, the page's URL, its start lines."""
    proc = subprocess.Popen([*HGS, "monitor", "--port", "0", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.strip())
        if "http://" in line and "--bind" not in args or "token=" in line and "bound to" in line:
            break
    url = next((word for line in lines for word in line.split() if word.startswith("http://")), None)
    assert url, f"hgs monitor printed no address: {lines}"
    return proc, url, lines


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def newest(url: str) -> dict:
    """The newest telemetry record the monitor holds (the runtime's own figures)."""
    _, body = http(url.split("?")[0] + "api/data?after=0")
    records = json.loads(body)["records"]
    assert records, "no telemetry reached the monitor"
    return records[-1]


def wait_for(condition, timeout: float, what: str, every: float = 0.05, seen=None):
    """``condition()``'s first true value within ``timeout``; else an error naming ``what`` (and what
    ``seen()`` shows then)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"not within {timeout} s: {what}" + (f" (seen: {seen()})" if seen is not None else ""))


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Demo(NamedTuple):
    url: str  # the monitor's page
    monitor: subprocess.Popen
    hub: Observer  # a node on the bus that only listens: the runtime's frames as they crossed it
    events: Path  # the runtime's log lines (JSON)
    emulator_started: float  # time.monotonic() when the emulator started: its injections count from it


@pytest.fixture(scope="module")
def demo(browser, tmp_path_factory):
    """``hgs emulate --inject`` and ``hgs run`` on one bus, the run streaming telemetry to ``hgs monitor``
    (started once the browser has: its start-up loads the machine for seconds).

    Four processes share two cores with the browser: the emulator and the hub run SCHED_FIFO below
    the runtime's loop where permitted, and the demo states the HIL suite's
    tolerances: a feed is stale after 12 periods (100 ms) rather than 3, and missed deadlines fault
    at 120 per 120 cycles; the one fault the test looks for is the injected one."""
    control, telemetry = free_udp_port(), free_udp_port()
    bus = HubProcess()
    hub = bus.observer(keep_ids=(STATUS.frame_id, COMMAND.frame_id))
    sets = [*bus.options(), "--set", "sim.emulate=false", "--set", "watchdog.enable_on_start=true",
            "--set", "watchdog.stale_periods=12", "--set", "watchdog.deadline_misses_to_fault=120",
            "--set", f"udp.control_port={control}", "--set", "sim.pulse_start_s=3"]
    monitor, url, _ = start_monitor("--telemetry", str(telemetry), *sets)
    logs = tmp_path_factory.mktemp("run")
    events = logs / "events.log"
    with (logs / "emulator.log").open("w") as elog, events.open("w") as log:
        emulator_started = time.monotonic()
        emulator = subprocess.Popen([*HGS, "emulate", "--duration", "300", "--inject", f"crc@{FAULT_AT_S}:{FAULT_FOR_S}",
                                     *sets], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=elog,
                                    preexec_fn=realtime)  # a steering unit keeps its timing, whatever else runs
        run = subprocess.Popen([*HGS, "run", "--duration", "240", "--no-record", "--no-status", "--log-format", "json",
                                "--telemetry", str(telemetry), *sets], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=log)
    try:
        wait_for(lambda: json.loads(http(url + "api/data?after=0")[1])["records"], 30, "telemetry at the monitor")
        yield Demo(url, monitor, hub, events, emulator_started)
    finally:
        stop(run)
        stop(emulator)
        stop(monitor)
        hub.close()
        bus.close()


def status_frames(hub: Observer, since: float = 0.0) -> list[dict]:
    """The runtime's status frames off the bus since ``since`` (time.time()), decoded by the DBC."""
    return [{"t": f.t, **STATUS.decode(f.data)} for f in hub.seen(STATUS.frame_id, since)]


def command_frames(hub: Observer, since: float = 0.0) -> list[dict]:
    return [{"t": f.t, **COMMAND.decode(f.data)} for f in hub.seen(COMMAND.frame_id, since)]


def injection_over(url: str, quiet_s: float = 1.0):
    """A condition: the runtime's count of rejected frames has not grown for ``quiet_s``."""
    last = {"count": -1, "since": time.monotonic()}

    def over() -> bool:
        count = sum(n for by_reason in newest(url)["rejected"].values() for n in by_reason.values())
        if count != last["count"]:
            last.update(count=count, since=time.monotonic())
        return count > 0 and time.monotonic() - last["since"] >= quiet_s

    return over


def bus_state(hub: Observer) -> str:
    """The state the runtime's newest status frame carries (its DBC value name)."""
    frames = hub.seen(STATUS.frame_id, time.time() - 0.5)
    return str(STATUS.decode(frames[-1].data)["State"]) if frames else "no status frame"


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in BROWSER_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()


def probe(driver, name: str):
    return driver.execute_script(f"return window.hgsMonitor && window.hgsMonitor.{name};")


def banner(driver) -> tuple[str, str]:
    el = driver.find_element(By.ID, "banner")
    return el.get_attribute("class"), driver.find_element(By.ID, "banner-state").text


def test_the_page_follows_the_runtime_and_its_controls_reach_it(browser, demo):
    url, monitor, hub = demo.url, demo.monitor, demo.hub
    browser.get(url)
    # the page and everything it loads came from the monitor itself
    wait_for(lambda: (probe(browser, "draws") or 0) > 10, 20, "the page drawing")
    origin = url.split("/")[2]
    resources = browser.execute_script("return performance.getEntriesByType('resource').map(e => e.name);")
    assert resources and all(r.split("/")[2] == origin for r in resources), resources
    wait_for(lambda: banner(browser)[0] == "banner active", 20, "the banner green (ACTIVE)",
             seen=lambda: (banner(browser), bus_state(hub), newest(url)))
    assert banner(browser)[1] == "ACTIVE" and bus_state(hub) == "ACTIVE"

    # the charts update: new cycles drawn, new pixels
    chart = browser.find_element(By.ID, "chart-torque")
    k0, pixels0 = probe(browser, "lastK"), browser.execute_script("return arguments[0].toDataURL();", chart)
    wait_for(lambda: probe(browser, "lastK") > k0 + 60, 10, "half a second of new cycles drawn")
    assert browser.execute_script("return arguments[0].toDataURL();", chart) != pixels0

    # cycle to pixels: the record's wall-clock time to the frame that drew it
    browser.execute_script("window.hgsMonitor.latencies.length = 0;")
    cpu0, t0 = cpu_seconds(monitor.pid), time.monotonic()
    time.sleep(5)
    cpu = (cpu_seconds(monitor.pid) - cpu0) / (time.monotonic() - t0)
    latencies = sorted(probe(browser, "latencies"))
    assert len(latencies) > 300, len(latencies)
    p99 = latencies[min(len(latencies) - 1, int(0.99 * (len(latencies) - 1) + 0.5))]
    median = latencies[len(latencies) // 2]
    print(f"\nmonitor: update latency cycle to pixels median {median * 1e3:.1f} ms, p99 {p99 * 1e3:.1f} ms "
          f"({len(latencies)} records); monitor CPU {cpu * 100:.1f} % of one core at 120 Hz with one page open")
    assert p99 < 0.5, f"p99 {p99 * 1e3:.0f} ms"
    SHOTS.mkdir(parents=True, exist_ok=True)
    browser.save_screenshot(str(SHOTS / "screenshot.png"))

    # a fault injected into the emulator (its unit's frames with a wrong CRC): the banner turns red
    assert time.monotonic() - demo.emulator_started < FAULT_AT_S - 1, "the steps before the fault took too long"
    assert banner(browser)[0] == "banner active"
    wait_for(lambda: banner(browser)[0] == "banner fault", FAULT_AT_S + 20, "the banner red (FAULT)", every=0.1)
    assert time.monotonic() - demo.emulator_started >= FAULT_AT_S - 1  # the injection's doing, not before it
    assert "fault steering invalid" in browser.find_element(By.ID, "banner-detail").text
    record = newest(url)
    assert record["fault"] == "STEERING_INVALID" and record["rejected"].get("EPS_Status", {}).get("CRC", 0) > 0
    faulted = [f for f in status_frames(hub, time.time() - 2.0) if str(f["State"]) == "FAULT"]
    assert faulted and {f["FaultCode"] for f in faulted} == {3}  # STEERING_INVALID on the bus too
    browser.save_screenshot(str(SHOTS / "screenshot-fault.png"))
    # the reset button, once the injection is over (no frame rejected for a second) and its bad frames
    # out of the feed's history: the runtime leaves FAULT, on the bus as on the page
    wait_for(injection_over(url), FAULT_FOR_S + 15, "the injection over", every=0.1,
             seen=lambda: newest(url)["rejected"])
    time.sleep(0.5)
    assert newest(url)["state"] == "FAULT"  # latched: held until a reset
    browser.find_element(By.ID, "ctl-reset").click()
    wait_for(lambda: newest(url)["state"] != "FAULT", 10, "the fault reset in the runtime", seen=lambda: newest(url))
    wait_for(lambda: banner(browser)[0] != "banner fault", 10, "the banner no longer red",
             seen=lambda: (banner(browser), newest(url)))
    wait_for(lambda: bus_state(hub) == "ACTIVE", 10, "guidance on again after the reset (status frames)")

    # disable: guidance off in the runtime, seen in its status and command frames on the bus
    clicked = time.time()
    browser.find_element(By.ID, "ctl-disable").click()
    wait_for(lambda: bus_state(hub) == "STANDBY", 10, "STANDBY in the runtime's status frames")
    wait_for(lambda: banner(browser)[1] == "STANDBY", 10, "the banner grey (STANDBY)")
    assert banner(browser)[0] == "banner standby"
    frames = status_frames(hub, clicked)
    states = [str(f["State"]) for f in frames]
    assert states[0] in ("ACTIVE", "RAMP_OUT") and states[-1] == "STANDBY"
    off = states.index("STANDBY")
    assert set(states[off:]) == {"STANDBY"}, states[off:]  # off it stays: no request, no guidance
    assert set(states[:off]) <= {"ACTIVE", "RAMP_OUT"}
    commands = command_frames(hub, frames[off]["t"])
    assert commands and all(c["Enable"] == 0 and c["TorqueRequest"] == 0 for c in commands)
    record = newest(url)
    assert (record["requested"], record["enable"], record["state"], record["cmd"]) == (False, False, "STANDBY", 0.0)
    browser.save_screenshot(str(SHOTS / "screenshot-standby.png"))
    browser.find_element(By.ID, "ctl-enable").click()
    wait_for(lambda: bus_state(hub) == "ACTIVE", 10, "guidance on again in the runtime's status frames")
    # mark event: the runtime logs the trial mark
    browser.find_element(By.ID, "ctl-mark").click()
    wait_for(lambda: any(json.loads(line).get("event") == "trial_mark" and json.loads(line).get("mark") == 1
                         for line in demo.events.read_text().splitlines() if line.startswith("{")),
             10, "the runtime's trial_mark event")


def test_a_read_only_monitor_shows_no_controls_and_refuses_them(browser):
    monitor, url, lines = start_monitor("--read-only", "--telemetry", str(free_udp_port()),
                                        "--set", f"udp.control_port={free_udp_port()}")
    try:
        assert "read-only" in lines[-1]
        browser.get(url)
        wait_for(lambda: (probe(browser, "draws") or 0) > 2, 20, "the page drawing")
        assert browser.find_elements(By.ID, "controls") == []
        assert browser.find_elements(By.CSS_SELECTOR, "[data-action], #ctl-preset") == []
        assert banner(browser)[1] == "NO DATA"
        status, body = http(url + "api/control", b'{"action": "enable"}', {"Content-Type": "application/json"})
        assert status == 403 and b"read-only" in body
    finally:
        stop(monitor)


def test_a_monitor_bound_beyond_loopback_refuses_a_request_without_its_token(browser):
    monitor, url, lines = start_monitor("--bind", "0.0.0.0", "--read-only", "--telemetry", str(free_udp_port()))
    try:
        token = url.split("token=")[1]
        assert any(f"token={token}" in line and "bound to 0.0.0.0" in line for line in lines), lines
        local = url.replace("0.0.0.0", "127.0.0.1")
        bare = local.split("?")[0]
        for path in ("", "api/meta", "api/data", "assets/monitor.js"):
            assert http(bare + path)[0] == 403, path
        assert http(bare + "api/meta?token=wrong")[0] == 403
        assert http(bare + "api/meta", headers={"X-HGS-Token": token})[0] == 200
        browser.get(local)  # the printed address, with its token: the whole page works
        wait_for(lambda: (probe(browser, "draws") or 0) > 2, 20, "the page drawing with the token")
        assert banner(browser)[1] == "NO DATA"
    finally:
        stop(monitor)


def test_a_finished_trial_plays_back_with_a_time_slider(browser, tmp_path):
    folder = tmp_path / "trial"
    done = subprocess.run([*HGS, "sim", "--duration", "30", "--no-progress", "--out", str(folder),
                           "--set", "sim.pulse_start_s=5"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    monitor, url, lines = start_monitor("--trial", str(folder))
    try:
        assert "read-only (a trial's playback)" in lines[-1]
        browser.get(url)
        wait_for(lambda: (probe(browser, "records") or 0) == 3600, 20, "the trial's 3600 cycles loaded")
        assert browser.find_elements(By.CSS_SELECTOR, "[data-action]") == []
        slider = browser.find_element(By.ID, "slider")
        assert float(slider.get_attribute("max")) == pytest.approx(3599 / 120, abs=1e-3)
        # the slider to 0.5 s (ramping in), then to 12 s (guidance on, after the pulse)
        for t, state in ((0.5, "RAMP IN"), (12.0, "ACTIVE")):
            browser.execute_script("arguments[0].value = arguments[1];"
                                   "arguments[0].dispatchEvent(new Event('input'));", slider, str(t))
            wait_for(lambda: banner(browser)[1] == state, 5, f"the banner at {t} s: {state}")
            assert browser.find_element(By.ID, "clock").text == f"t = {t:.2f} s"
        SHOTS.mkdir(parents=True, exist_ok=True)
        browser.save_screenshot(str(SHOTS / "screenshot-playback.png"))
        browser.find_element(By.ID, "play").click()  # plays on from 12 s in real time
        wait_for(lambda: float(browser.find_element(By.ID, "slider").get_attribute("value")) > 12.3, 5, "playing")
    finally:
        stop(monitor)
