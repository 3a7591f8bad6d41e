"""The compliant port and the estimators in the demo: options through the CLI, the scene, the panel."""

from __future__ import annotations

import math
import time

import numpy as np

from app.cli import parse_args
from app.runs import simulation_options
from app.server import DemoConfig, DemoServer
from bench.wsclient import browser_in_background
from hisar import commands as cmd
from hisar.estimator import ESTIMATORS
from hisar.port import PortOptions
from hisar.simulation import SimulationOptions
from hisar.tasks import Mode
from tests.waiting import SETTLE_S


def test_the_cli_takes_the_port_model_the_noise_and_the_estimator():
    args = parse_args(["--port-model", "compliant", "--encoder-noise", "0.005", "--estimator", "least-squares"])
    assert (args.port_model, args.encoder_noise, args.estimator) == ("compliant", 0.005, "least-squares")
    defaults = parse_args([])
    assert (defaults.port_model, defaults.encoder_noise, defaults.estimator) == ("ideal", 0.0, "two-line")
    # The others run alongside only when asked for: side by side they cost a third of the cycle.
    assert simulation_options(defaults).watch == ()
    assert set(simulation_options(parse_args(["--compare-estimators"])).watch) == set(ESTIMATORS)


def test_the_scene_and_the_panel_show_the_moving_pivot_its_push_and_both_estimators(tmp_path):
    options = SimulationOptions(PortOptions("compliant"), math.radians(0.005), "least-squares", tuple(ESTIMATORS))
    demo = DemoServer(DemoConfig(port=0, control_process=False, simulation=options, record_dir=tmp_path))
    demo.start()
    try:
        with browser_in_background(
            f"ws://127.0.0.1:{demo.port}"
        ):  # a browser: the arm is drawn in each browser's own scene
            loop = demo.loop
            loop.submit(cmd.SetMode(Mode.TRANSLATE_GAZE))
            end = time.monotonic() + 1.5
            while time.monotonic() < end:  # pan right, as the GUI's held button does
                loop.submit(cmd.Jog((1.0, 0.0), "hold"))
                time.sleep(0.1)
            loop.submit(cmd.Jog((1.0, 0.0), "release"))
            time.sleep(0.5)
            report = loop.latest
            cycle = report.cycle_report
            assert cycle.plant.port_model == "compliant"
            assert np.linalg.norm(cycle.plant.pivot - loop.port) > 1e-4  # the wall gave
            assert {u.name for u in (cycle.estimator, *(u for _, u in cycle.watched))} == set(ESTIMATORS)
            # The publisher has drawn it: the pivot, a force arrow from it, a point and axes per estimator.
            deadline = time.monotonic() + SETTLE_S
            while not demo.clients:  # (a browser's panel shows before it is listed)
                assert time.monotonic() < deadline, "the browser was never listed"
                time.sleep(0.05)
            view = next(iter(demo.clients.values())).arm.port_view  # (each browser's scene has its own)
            while time.monotonic() < deadline and not np.allclose(
                view.pivot.position, loop.latest.cycle_report.plant.pivot
            ):
                time.sleep(0.05)
            np.testing.assert_allclose(view.pivot.position, loop.latest.cycle_report.plant.pivot, atol=1e-6)
            arrow = np.asarray(view.force.points)
            assert np.linalg.norm(arrow[0, 1] - arrow[0, 0]) > 0  # a force of the wall, drawn
            for name in ESTIMATORS:
                assert view.points[name].visible and view.axes[name].visible
            assert "port (compliant)" in demo.status.text.content and "λ̂ errors" in demo.status.text.content
            # A session file cannot hold this state: recording is refused (the server shows why).
            loop.record(tmp_path / "s.jsonl")
            time.sleep(0.2)
            assert loop.recording is None and not (tmp_path / "s.jsonl").exists()
    finally:
        demo.stop()


def test_the_driver_switches_the_port_from_the_panel_and_every_page_follows() -> None:
    """Over the protocol, as browsers send it: a watcher's choice is dropped, a value not among the
    choices is refused, the driver's reaches the loop (in its own process) and every dropdown follows."""
    import asyncio

    from bench.wsclient import RawClient, run

    demo = DemoServer(DemoConfig(port=0))
    demo.start()

    async def connected(name: str) -> tuple[RawClient, asyncio.Task]:  # type: ignore[type-arg]
        client = RawClient(f"ws://127.0.0.1:{demo.port}", name)
        await client.connect()
        receiver = asyncio.create_task(client.receive())
        await client.wait_for_element("Port", timeout=30.0)
        return client, receiver

    async def until(condition, timeout: float = SETTLE_S) -> None:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, "not within the time allowed"
            await asyncio.sleep(0.02)

    def model() -> str:
        return demo.loop.latest.cycle_report.plant.port_model  # (the publisher refreshes it)

    async def scenario() -> None:
        driver, r1 = await connected("driver")  # the first page drives
        watcher, r2 = await connected("watcher")
        await watcher.set_value("Port", "compliant")
        await driver.set_value("Port", "rubber")
        await asyncio.sleep(0.5)
        assert model() == "ideal"
        assert watcher.notified("You are watching") and driver.notified("Value refused")
        await driver.set_value("Port", "compliant")
        await until(lambda: model() == "compliant")
        uuid = watcher.elements["Port"]
        await until(lambda: watcher.values.get(uuid) == "compliant")  # the watcher's page shows it too
        await until(lambda: "port (compliant)" in demo.status.text.content)
        await driver.set_value("Port", "ideal")
        await until(lambda: model() == "ideal" and watcher.values.get(uuid) == "ideal")
        for client, receiver in ((driver, r1), (watcher, r2)):
            receiver.cancel()
            await client.close()

    try:
        run(scenario())
        assert demo.loop.monitor is not None and not demo.loop.monitor.broken
    finally:
        demo.stop()
