"""The page's keys reach its hotkeys wherever the focus sits, but in a field that takes typing.

viser's hotkeys (``gui.add_command``) listen on the document and ignore a key typed into an input
element. So a key goes elsewhere when a control has the focus: viser's panel chrome (the Expand
and Minimize buttons of a folded panel, a panel's tab: a click on the control panel's title folds
it and puts the focus on its Expand button) takes Space and Enter for itself, a tab also the left
and right arrows, and stops them there; a focused checkbox takes every key as typing, so that
after a click on "Shadows" no key drove; a focused button takes Space as a click of its own. The
person, who sees no focus ring, found that "the keyboard drives nothing".

viser's page runs none of our code, but an element's event handler in the HTML we give it does run
(``gui.add_html`` sets innerHTML: a ``<script>`` does not run, an ``onerror`` does). One such handler
installs, once per page, a listener that sees each key first (capture, on the window): one of our
hotkeys, pressed without Ctrl, Alt or Meta while the focus is on a control that takes no typing,
is taken from that control (its focus dropped, so that its repeats and its release go to the page)
and handed to the page's hotkeys as if the page had the focus. A text field, a number field or a
slider keeps its keys: typing the control token, or the arrows on the speed slider, are the
person's.
"""

from __future__ import annotations

import html
import json
from collections.abc import Iterable

# What keeps its keys: fields that take typing, and sliders (their arrows are theirs).
TYPING = (
    "input:not([type=checkbox]):not([type=radio]):not([type=button]):not([type=submit]):not([type=reset]),"
    " textarea, select, [contenteditable], [role=slider], [role=spinbutton], [role=combobox], [role=textbox]"
)

_SCRIPT = """(() => {
  if (window.__hisarKeys) return;
  window.__hisarKeys = true;
  const keys = new Set(KEYS);
  window.addEventListener('keydown', (event) => {
    const target = event.target;
    if (!(target instanceof Element) || target === document.body || target === document.documentElement) return;
    if (event.ctrlKey || event.altKey || event.metaKey || !keys.has(event.key.toLowerCase())) return;
    if (target.closest(TYPING)) return;
    event.preventDefault();
    event.stopImmediatePropagation();
    target.blur();
    document.body.dispatchEvent(new KeyboardEvent('keydown', {
      key: event.key, code: event.code, shiftKey: event.shiftKey, repeat: event.repeat,
      bubbles: true, cancelable: true,
    }));
  }, true);
})()"""


def page_keys_html(keys: Iterable[str]) -> str:
    """The HTML whose handler installs the listener, for ``keys`` (KeyboardEvent.key names, lower case)."""
    script = _SCRIPT.replace("KEYS", json.dumps(sorted(set(keys)))).replace("TYPING", json.dumps(TYPING))
    return f'<img src="data:," alt="" hidden onerror="{html.escape(script, quote=True)}">'
