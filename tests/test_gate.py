"""The gate's rules, element by element, and the hooks it needs in viser (which are private API)."""

from __future__ import annotations

import inspect

import viser
from viser.infra import _infra

from app.edge import viser_hooks
from app.edge.gate import MessageGate, _host_name, allowed_hosts, value_refusal


def test_the_viser_internals_the_gate_wraps_are_still_there() -> None:
    # A viser upgrade that renames or reshapes these must fail here, not silently ungate the server.
    consumer = viser_hooks._original_consumer
    assert list(inspect.signature(consumer).parameters) == ["websocket", "handle_message", "message_class"]
    assert "_message_consumer(connection, handle_incoming, message_class)" in inspect.getsource(_infra)
    assert "websockets.asyncio.server.serve(" in inspect.getsource(_infra)
    assert "process_request=" in inspect.getsource(_infra)


def test_host_names_and_the_names_a_server_answers_to() -> None:
    assert _host_name("localhost:8080") == "localhost"
    assert _host_name("[::1]:8080") == "::1"
    assert _host_name("Evil.Example") == "evil.example"
    loopback = allowed_hosts("127.0.0.1")
    assert {"127.0.0.1", "localhost", "::1"} <= loopback and "evil.example" not in loopback
    everywhere = allowed_hosts("0.0.0.0", ["hisar.example"])
    assert "hisar.example" in everywhere and "0.0.0.0" not in everywhere
    assert allowed_hosts("192.0.2.7") == {"192.0.2.7"}  # one address: that one only


def test_each_element_takes_only_its_own_kind_of_value() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        gui = server.gui
        slider = gui.add_slider("Speed", min=10, max=100, step=5, initial_value=50)
        assert value_refusal(slider, 40) is None
        assert value_refusal(slider, 1e9) and value_refusal(slider, float("nan")) and value_refusal(slider, "50")
        assert value_refusal(slider, True)  # a bool is not a number here
        group = gui.add_button_group("Store view", ["1", "2", "3"])
        assert value_refusal(group, "2") is None and value_refusal(group, "nan") and value_refusal(group, 2)
        dropdown = gui.add_dropdown("Replay speed", ["1×", "2×"], initial_value="1×")
        assert value_refusal(dropdown, "2×") is None and value_refusal(dropdown, "1000×")
        checkbox = gui.add_checkbox("Horizon", initial_value=False)
        assert value_refusal(checkbox, True) is None and value_refusal(checkbox, "yes")
        text = gui.add_text("Token", initial_value="")
        assert value_refusal(text, "s3cret") is None and value_refusal(text, "x" * 10_000) and value_refusal(text, 7)
        button = gui.add_button("Stop")
        assert value_refusal(button, True) is None and value_refusal(button, {"evil": 1})
    finally:
        server.stop()


def test_only_our_own_page_may_open_the_websocket() -> None:
    rules = MessageGate(None, lambda _: True, lambda _: None, lambda *_: None, allowed_hosts("127.0.0.1"))

    def upgrade(host: str, origin: str | None) -> str | None:
        headers = {"Host": host, "Upgrade": "websocket"}
        if origin is not None:
            headers["Origin"] = origin
        return rules.check_request(headers)

    assert upgrade("localhost:8080", "http://localhost:8080") is None
    assert upgrade("localhost:9000", "http://localhost:9000") is None  # a container's port mapped to 9000
    assert upgrade("127.0.0.1:8080", None) is None  # a tool on this machine, not a page
    assert upgrade("localhost:8080", "http://evil.example") is not None
    assert upgrade("localhost:8080", "http://localhost:3000") is not None  # another page on this machine
    assert upgrade("localhost:8080", "null") is not None  # a sandboxed frame or a file:// page
    assert upgrade("evil.example:8080", "http://evil.example:8080") is not None  # DNS rebinding
    assert rules.check_request({"Host": "evil.example"}) is not None
