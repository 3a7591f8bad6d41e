"""The pixels a page draws: half of them, unasked, where the browser draws 3D in software.

viser draws its canvas at the screen's pixel ratio (stepping down to 0.75 of it when slow) unless
the page's URL fixes it (``?fixedDpr=``, read once, at load). A page that renders WebGL in software
(a hospital PC or a VM without a usable GPU, a remote desktop) pays for every pixel of every frame:
at half resolution (bench.page_cost, 1280x720, a 2-core VM) its idle page cost 0.10-0.20 core
instead of 0.29-0.41, and it showed the scope monitor's pictures 3.5-6.2 times a second instead of
2.2-2.4. The server cannot know a page's renderer, so the page decides: a handler in the HTML we
give it (``gui.add_html`` runs an ``onerror``, as app/input/page_keys.py) asks WebGL for its
renderer, as viser's own warning does, and where it is software and the URL chose nothing, reloads
the page at half resolution, marked ``resolution=auto``. Such a page says so in a note over the
view, with the way back (``resolution=full``, which the URL keeps), at the bottom's middle (the scope
monitor's panel holds the bottom left, viser's notices the top left); the Camera folder's links
choose either way by hand.
"""

from __future__ import annotations

import html
import json

AUTO_DPR = 0.5  # the pixel ratio a software-rendering page gets unasked
NOTE_ID = "hisar-resolution-note"
NOTE_TEXT = "Half resolution: this browser draws 3D without a GPU."
FULL_LINK_TEXT = "Full resolution"

RESOLUTION_LINKS = (
    f"**Resolution:** [full](./?resolution=full) · [half](./?fixedDpr={AUTO_DPR}), for a browser that draws 3D "
    "without a GPU (a VM, a remote desktop): smoother, and the monitor's picture comes more often. "
    "A page that draws in software starts at half."
)

_SCRIPT = """(() => {
  if (window.__hisarResolution) return;
  window.__hisarResolution = true;
  const params = new URLSearchParams(location.search);
  const software = () => {
    try {
      const gl = document.createElement('canvas').getContext('webgl');
      if (!gl) return false;
      const info = gl.getExtension('WEBGL_debug_renderer_info');
      const renderer = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
      const lose = gl.getExtension('WEBGL_lose_context');
      if (lose) lose.loseContext();
      return /swiftshader|llvmpipe|softpipe|software/i.test(renderer);
    } catch (error) { return false; }
  };
  const at = (query) => location.pathname + (query.toString() ? '?' + query : '') + location.hash;
  if (!params.has('fixedDpr') && !params.has('resolution') && software()) {
    params.set('fixedDpr', String(AUTO_DPR));
    params.set('resolution', 'auto');
    location.replace(at(params));
    return;
  }
  if (params.get('resolution') !== 'auto' || document.getElementById(NOTE_ID)) return;
  const full = new URLSearchParams(params);
  full.delete('fixedDpr');
  full.set('resolution', 'full');
  const note = document.createElement('div');
  note.id = NOTE_ID;
  note.setAttribute('role', 'status');
  note.style.cssText = 'position:fixed;left:50%;transform:translateX(-50%);bottom:12px;z-index:1000;padding:6px 10px;'
    + 'border-radius:6px;background:rgba(20,24,28,0.82);color:#f1f3f5;font:13px/1.4 system-ui,sans-serif';
  note.textContent = NOTE_TEXT + ' ';
  const link = document.createElement('a');
  link.href = at(full);
  link.textContent = FULL_LINK_TEXT;
  link.style.cssText = 'color:#74c0fc;text-decoration:underline';
  note.appendChild(link);
  document.body.appendChild(note);
})()"""


def auto_resolution_html() -> str:
    """The (invisible) HTML whose handler halves a software-rendering page's pixels and says so."""
    script = _SCRIPT
    for name, value in {
        "AUTO_DPR": json.dumps(AUTO_DPR),
        "NOTE_ID": json.dumps(NOTE_ID),
        "NOTE_TEXT": json.dumps(NOTE_TEXT),
        "FULL_LINK_TEXT": json.dumps(FULL_LINK_TEXT),
    }.items():
        script = script.replace(name, value)
    return f'<img src="data:," alt="" hidden onerror="{html.escape(script, quote=True)}">'
