"""Where a click on tissue goes, in the scene or on a monitor's picture: the point to centre in the
image, or the centre of a no-go sphere while that browser picks one (app.panel.nogo)."""

from __future__ import annotations

import secrets
from collections.abc import Callable

from app.input.seam import InputSeam
from app.panel.controls import ClientControls
from hisar import commands as cmd

Point = tuple[float, float, float]  # in {b}, m


class TissueClicks:
    """Routes the clicks of every browser (viser's threads and event loop; reads a copy of the clients)."""

    def __init__(
        self,
        clients: Callable[[], list[ClientControls]],
        tissue_hit: Callable[..., Point | None],
        seam: InputSeam,
        may_drive: Callable[[int], bool],
    ) -> None:
        self.clients, self.tissue_hit, self.seam, self.may_drive = clients, tissue_hit, seam, may_drive

    def monitor_clicked(self, token: str, query: str) -> int:
        """A click on a monitor's picture (the image map's ``?x,y``; on viser's event loop): the tissue
        under it, as a click on it in the scene. The HTTP status: 204, the page stays."""
        controls = next((c for c in self.clients() if secrets.compare_digest(c.monitor.token, token)), None)
        if controls is None:
            return 404
        try:
            x, y = (int(v) for v in query.split(","))
        except ValueError:
            return 400
        client_id = controls.client.client_id
        ray = controls.monitor.ray_at(x, y)
        point = self.tissue_hit(*ray) if ray is not None else None
        if point is None:
            self.seam.notify(client_id, "Nothing to centre", "There is no tissue at that point of the image.")
        else:
            self.tissue_clicked(client_id, point)
        return 204

    def tissue_clicked(self, client_id: int, point: Point) -> None:
        """The centre of a no-go sphere if that browser is picking one, else the point to centre."""
        controls = next((c for c in self.clients() if c.client.client_id == client_id), None)
        if controls is not None and controls.no_go.picking and self.may_drive(client_id):
            controls.no_go.picked(point)
        else:
            self.seam.submit(client_id, cmd.CentreOn(point))
