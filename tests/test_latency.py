"""The latency meter (stamps the page echoes) and the delay line of --delay-ms, on a fake clock."""

from __future__ import annotations

import asyncio
import math

import pytest

from app.edge.latency import APPLY_MARGIN_S, PENDING_S, DelayLine, LatencyMeter
from bench.wsclient import run as in_a_thread
from tests.waiting import eventually


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_an_input_is_timed_to_the_echo_of_the_first_picture_made_after_it_reached_the_loop() -> None:
    clock = Clock()
    meter = LatencyMeter(clock)
    meter.input(arrived=100.0, handed=100.150)  # 150 ms injected on the way in
    assert meter.stamp("picture", state_read=100.151) is None  # read before the loop could apply it
    clock.now = 100.2
    stamp = meter.stamp("picture", state_read=100.150 + APPLY_MARGIN_S)
    assert stamp is not None
    assert meter.stamp("picture", state_read=100.3) is None  # the input is shown once
    assert meter.echo(stamp, at=100.42)  # the page fetched the stamp's image
    p50, p95, n = meter.percentiles("picture")
    assert n == 1 and p50 == pytest.approx(0.42) and p95 == pytest.approx(0.42)
    assert math.isnan(meter.percentiles("scene")[0])  # the scene's stamp is still to come
    assert not meter.echo(stamp)  # an echo counts once; a stranger's stamp not at all
    assert not meter.echo("p999")


def test_percentiles_and_the_panel_row() -> None:
    clock = Clock()
    meter = LatencyMeter(clock)
    for k in range(20):
        t = 100.0 + k
        meter.input(arrived=t, handed=t)
        clock.now = t + 0.05
        stamp = meter.stamp("scene", state_read=t + APPLY_MARGIN_S)
        assert stamp is not None and meter.echo(stamp, at=t + 0.1 + 0.01 * k)  # 100 ... 290 ms
    p50, p95, n = meter.percentiles("scene")
    assert n == 20 and p50 == pytest.approx(0.195) and p95 == pytest.approx(0.2805)
    assert meter.row(delay_s=0.15) == "p50 / p95: monitor –, scene 195 / 281 ms (+150 ms each way injected)"


def test_inputs_nothing_showed_are_forgotten() -> None:
    clock = Clock()
    meter = LatencyMeter(clock)
    meter.input(arrived=100.0, handed=100.0)
    clock.now = 100.0 + PENDING_S + 1
    assert meter.stamp("picture", state_read=clock.now) is None


def test_a_delay_line_delivers_in_order_after_its_delay() -> None:
    delivered: list[tuple[int, float]] = []
    put_at: list[float] = []

    async def run() -> None:
        loop = asyncio.get_running_loop()
        line = DelayLine(0.05, lambda item: delivered.append((item, loop.time())))
        for item in range(5):
            put_at.append(loop.time())
            line.put(item)
            await asyncio.sleep(0.002)
        await eventually(lambda: len(delivered) == 5, "the delay line never delivered all five")
        line.close()

    in_a_thread(run())  # (playwright's sync API may hold an event loop on this thread)
    assert [item for item, _ in delivered] == [0, 1, 2, 3, 4]
    assert all(at >= put_at[item] + 0.05 - 1e-3 for item, at in delivered)  # none early


def test_a_delay_line_refuses_a_negative_or_infinite_delay() -> None:
    for bad in (-0.1, math.inf, math.nan):
        with pytest.raises(ValueError):
            DelayLine(bad, print)


def test_a_stamped_picture_carries_its_echo_and_an_unstamped_one_none() -> None:
    from app.edge.latency import ECHO_PATH
    from app.monitor.picture import picture_html

    stamped, plain = picture_html("AAAA", "tok", "p3"), picture_html("AAAA", "tok")
    assert f'src="{ECHO_PATH}tok?p3"' in stamped and ECHO_PATH not in plain
    assert stamped.endswith(plain)  # the picture itself is the same


def test_the_echo_route_finds_the_browser_s_meter_by_its_token() -> None:
    from app.edge.latency import Echoes

    clock = Clock()
    meter, echoes = LatencyMeter(clock), Echoes()
    echoes.add("tok", meter)
    meter.input(arrived=100.0, handed=100.0)
    clock.now = 100.3
    stamp = meter.stamp("picture", state_read=100.1)
    assert stamp is not None
    assert echoes("other", stamp) == 404 and echoes("tok", "p0") == 404  # a stranger's token or stamp
    assert echoes("tok", stamp) == 204 and meter.percentiles("picture")[2] == 1
    echoes.remove("tok")
    assert echoes("tok", stamp) == 404
