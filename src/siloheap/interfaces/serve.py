"""``siloheap serve CASE``: a page on this machine where the silo, material, inlets and height are edited.

The server is the standard library's :class:`http.server.ThreadingHTTPServer`, bound to
127.0.0.1 only. It serves three static files (``static/index.html``, ``static/app.js``
and plotly's JavaScript, read from the installed plotly package: no network is needed)
and answers one question, ``POST /api/solve``: the case's tables as the page has edited
them, and the height of the silo's top; back come the heap's surface (the similarity
shape, raised until its top first touches the silo's, on the finite-element mesh), a
section through it, the silo's outline, the inlets and the ``fill`` numbers. A bad value
comes back as the same one line as the CLI prints (``siloheap: error: ...``), from the
same :class:`~siloheap.errors.CaseError`. docs/interface.md says why these libraries.

The page's mesh size is the silo's largest extent over :data:`CELLS_ACROSS`: about
1 600 nodes on a disk, whose finite-element solve takes some 0.15 s, so that each change
is answered in under a second (docs/interface.md gives the measurements).
"""

import json
import math
import threading
import tomllib
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np

from ..errors import CaseError

__all__ = [
    "CELLS_ACROSS",
    "DIGITS",
    "page_case",
    "page_height",
    "page_heap",
    "read_tables",
    "solve_page",
    "make_server",
    "serve",
]

#: Mesh cells across the silo's largest extent on the page: h = extent / CELLS_ACROSS.
CELLS_ACROSS = 40
#: Significant digits of every number the page shows.
DIGITS = 4
#: Points along the page's section through the heap.
SECTION_POINTS = 201
#: The largest request body read (an edited case is a few hundred bytes).
MAX_REQUEST_BYTES = 2**20
#: Where the server listens: this machine only.
HOST = "127.0.0.1"
#: The page's files, beside this module.
STATIC = Path(__file__).with_name("static")
#: Keys that name a choice, never converted to numbers.
WORDS = ("shape", "kind", "title")
#: The keys of a source term that place its inlet on the cross-section.
POSITION_KEYS = ("at", "center")


def read_tables(path):
    """The tables of a case file, as written (quantities with units kept as text), once it validates.

    Raises
    ------
    CaseError
        As ``siloheap check`` would.
    """
    from ..problem.case import load_case

    load_case(path)
    with open(path, "rb") as fh:
        tables = tomllib.load(fh)
    return {key: tables[key] for key in ("title", "silo", "material", "source") if key in tables}


def _value(key, text):
    """A value typed in the page: a number, a list of numbers ("0.5, 0.2" or JSON), or text (a quantity)."""
    if key in WORDS or not isinstance(text, str):
        return text
    text = text.strip()
    for kind in (int, float):  # as TOML reads them: "1" an integer, "1.0" a float
        try:
            return kind(text)
        except ValueError:
            pass
    if text.startswith("["):
        try:
            return json.loads(text)
        except ValueError:
            return text
    if "," in text:
        try:
            return [float(part) for part in text.split(",")]  # a point: "0.5, 0.2"
        except ValueError:
            pass
    return text


def _convert(table):
    return {key: _value(key, value) for key, value in table.items()} if isinstance(table, dict) else table


def page_case(tables):
    """The case of the page's tables, on the page's mesh size (:data:`CELLS_ACROSS`).

    Parameters
    ----------
    tables : dict
        ``silo``, ``material``, ``source`` (a list) and optionally ``title``, as case-file
        tables; text that reads as a number (or a comma-separated list of numbers) is one.

    Returns
    -------
    siloheap.problem.case.Case
    """
    from ..problem.case import Case
    from ..problem.domains import Silo

    if not isinstance(tables, dict):
        raise CaseError("", "the page sent no case tables")
    data = {key: tables[key] for key in ("title", "silo", "material") if key in tables}
    data = {key: (value if key == "title" else _convert(value)) for key, value in data.items()}
    terms = tables.get("source")
    data["source"] = [_convert(term) for term in terms] if isinstance(terms, list) else terms
    silo = Silo.from_table(data.get("silo"), "silo")
    if silo.dim != 2:
        raise CaseError("silo.shape", f"the page draws the cross-section of a 2D silo (got {silo.kind!r})")
    data["grid"] = {"h": silo.span / CELLS_ACROSS}
    return Case.from_dict(data)


def page_height(text):
    """The height of the silo's top as ``fill`` takes it: a number (in the case's length unit) or a quantity."""
    value = _value("height", text)
    if isinstance(value, int | float) and not (math.isfinite(value) and value > 0):
        raise CaseError("height", f"must be a positive number (got {text!r})")
    return value


def _fill():
    try:
        from ..analyses.fill import fill_with_heap
    except ImportError:
        return None
    return fill_with_heap


#: The fill numbers the page shows, in order, with their labels.
FILL_ROWS = (
    ("time_to_full", "time to full"),
    ("stored_volume", "stored volume"),
    ("stored_mass", "stored mass"),
    ("effective_capacity", "effective capacity"),
    ("air_volume", "air volume"),
    ("wall_height_min", "heap at the wall, min"),
    ("wall_height_max", "heap at the wall, max"),
)


def _shown(value):
    return None if value is None else f"{value:.{DIGITS}g}"


def page_heap(case, height):
    """The heap when it first touches the top, and the rows of numbers the page shows.

    With ``siloheap fill`` (:func:`siloheap.analyses.fill.fill_with_heap`): its heap (the
    similarity shape raised to the top; one solve for the drawing and the numbers) and
    its numbers; without it, the finite-element similarity solution raised by H − max U
    and the similarity's own numbers.

    Parameters
    ----------
    case : Case
        The page's case (:func:`page_case`).
    height : float or str
        As :func:`page_height` gives it.

    Returns
    -------
    heap : SimilarityResult
        Its ``U`` the height of the heap's surface.
    rows : list of dict
        ``key``, ``label``, ``value`` (float or None), ``text`` (DIGITS significant
        digits, as shown), ``unit``.
    note : str
        Where the numbers come from.
    top : float
        The height of the top, in the case's length unit.
    """
    from ..problem.openings import is_open

    if is_open(case.silo):  # no similarity shape: fill runs the evolution, far from the page's second
        raise CaseError(
            "boundary", "the page fills closed silos: with open edges use siloheap fill CASE (docs/units.md §6)"
        )
    fill_with_heap = _fill()
    if fill_with_heap is not None:
        filled, heap = fill_with_heap(case, height)
        units = filled.units or {}
        rows = []
        for key, label in FILL_ROWS:
            value = getattr(filled, key)
            value = None if value is None else float(value)
            rows.append({"key": key, "label": label, "value": value, "text": _shown(value), "unit": units.get(key, "")})
        where = ", ".join(f"{x:.{DIGITS}g}" for x in filled.touch_point)
        note = f"siloheap fill ({filled.method}): the heap first touches the top at ({where})"
        return heap, rows, note, filled.height
    from dataclasses import replace

    from ..solutions.solve import similarity

    if isinstance(height, str):
        raise CaseError("height", f"must be a number (got {height!r})")
    result = similarity(case, "fe")
    U_max = float(result.U.max())
    wall = height - U_max + float(_wall_values(result).min())
    rows = [
        {"key": "c", "label": "rise speed c", "value": float(result.c)},
        {"key": "U_max", "label": "heap relief max U", "value": U_max},
        {"key": "wall_height_min", "label": "heap at the wall, min", "value": wall},
    ]
    for row in rows:
        row["value"] = float(row["value"])
        row["text"], row["unit"] = _shown(row["value"]), ""
    heap = replace(result, U=result.U + (height - U_max))
    return heap, rows, "similarity numbers (siloheap fill is not in this installation)", height


def _boundary_edges(cells):
    """Edges (k, 2) that belong to one triangle only: the silo's walls on the mesh."""
    edges = np.sort(np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return unique[counts == 1]


def _wall_values(result):
    return result.U[np.unique(_boundary_edges(result.cells))]


def _polyline(points, edges):
    """Wall edges as one x, y list with None between segments, for plotly."""
    xs, ys = [], []
    for a, b in edges:
        xs += [float(points[a, 0]), float(points[b, 0]), None]
        ys += [float(points[a, 1]), float(points[b, 1]), None]
    return xs, ys


def _listed(values):
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(values, dtype=float)]


def _section(result, z):
    """z along the horizontal line through the middle of the silo's bounding box."""
    from scipy.interpolate import LinearNDInterpolator

    lower, upper = result.points.min(axis=0), result.points.max(axis=0)
    x = np.linspace(lower[0], upper[0], SECTION_POINTS)
    y = 0.5 * (lower[1] + upper[1])
    values = LinearNDInterpolator(result.points, z)(np.column_stack([x, np.full_like(x, y)]))
    return {"x": _listed(x), "z": _listed(values), "y": float(y)}


def _inlets(case):
    out = []
    for k, term in enumerate(case.source):
        for key in POSITION_KEYS:
            position = getattr(term, key, None)
            if position is not None:
                out.append({"term": k, "key": key, "x": float(position[0]), "y": float(position[1])})
                break
    return out


def solve_page(tables, height):
    """The page's answer to one edit: the heap, its section, the outline, the inlets and the numbers.

    Parameters
    ----------
    tables : dict
        As :func:`page_case` takes them.
    height : str or float
        The silo's top, as :func:`page_height` takes it.

    Returns
    -------
    dict
        JSON-ready: ``ok`` True with ``surface`` (x, y, z, i, j, k: the heap when its top
        first reaches the silo's, :func:`page_heap`),
        ``section``, ``outline``, ``inlets``, ``numbers``, ``note``, ``h``, ``nodes``; or
        ``ok`` False and ``error``, the CLI's line.
    """
    try:
        case = page_case(tables)
        result, rows, note, top = page_heap(case, page_height(height))
    except CaseError as exc:
        return {"ok": False, "error": f"siloheap: error: {exc}"}
    z = result.U
    cells = np.asarray(result.cells)
    outline_x, outline_y = _polyline(result.points, _boundary_edges(cells))
    return {
        "ok": True,
        "title": case.title,
        "h": case.h,
        "nodes": len(result.points),
        "height": float(top),
        "surface": {
            "x": _listed(result.points[:, 0]),
            "y": _listed(result.points[:, 1]),
            "z": _listed(z),
            "i": cells[:, 0].tolist(),
            "j": cells[:, 1].tolist(),
            "k": cells[:, 2].tolist(),
        },
        "section": _section(result, z),
        "outline": {"x": outline_x, "y": outline_y},
        "inlets": _inlets(case),
        "numbers": rows,
        "note": note,
    }


def _plotly_js():
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


class _Handler(BaseHTTPRequestHandler):
    """GET the page's files and the starting case; POST /api/solve."""

    server_version = "siloheap"

    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        if self.server.verbose:
            super().log_message(format, *args)

    def _send(self, status, body, content_type):
        data = body.encode("utf-8") if isinstance(body, str) else body
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(data)

    def _json(self, payload, status=HTTPStatus.OK):
        self._send(status, json.dumps(payload, allow_nan=False), "application/json")

    def do_GET(self):
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, (STATIC / "index.html").read_bytes(), "text/html; charset=utf-8")
        elif path == "/app.js":
            self._send(HTTPStatus.OK, (STATIC / "app.js").read_bytes(), "text/javascript; charset=utf-8")
        elif path == "/plotly.js":
            self._send(HTTPStatus.OK, self.server.plotly_js, "text/javascript; charset=utf-8")
        elif path == "/api/case":
            self._json({"tables": self.server.tables, "height": self.server.height})
        else:
            self._send(HTTPStatus.NOT_FOUND, "not found", "text/plain; charset=utf-8")

    def do_POST(self):
        if self.path != "/api/solve":
            self._send(HTTPStatus.NOT_FOUND, "not found", "text/plain; charset=utf-8")
            return
        try:
            length = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            length = -1
        if not 0 < length <= MAX_REQUEST_BYTES:
            self._json({"ok": False, "error": "siloheap: error: the page's request has no body or is too large"})
            return
        try:
            request = json.loads(self.rfile.read(length))
            tables, height = request["tables"], request["height"]
        except (ValueError, KeyError, TypeError):
            self._json({"ok": False, "error": "siloheap: error: the page's request is not a case"})
            return
        with self.server.lock:  # one solve at a time: the two cores are the solver's
            answer = solve_page(tables, height)
        self._json(answer)


def make_server(tables, height, port=0, verbose=False):
    """A server for the page on 127.0.0.1:port (0: any free port); not yet serving.

    Parameters
    ----------
    tables : dict
        The starting case's tables (:func:`read_tables`).
    height : float or str
        The starting height of the silo's top.
    port : int
    verbose : bool
        Log each request on standard error.

    Returns
    -------
    http.server.ThreadingHTTPServer
        Its ``server_address`` gives the port; ``serve_forever()`` serves.
    """
    server = ThreadingHTTPServer((HOST, port), _Handler)
    server.daemon_threads = True
    server.tables, server.height, server.verbose = tables, height, verbose
    server.lock = threading.Lock()
    server.plotly_js = _plotly_js()
    return server


def serve(case_path, port=0, height=None, verbose=False, ready=print):
    """Serve the page of a case file until interrupted.

    Parameters
    ----------
    case_path : str or Path
    port : int
        0 picks a free port.
    height : float or str, optional
        The silo's top; default twice the silo's largest extent.
    ready : callable
        Called with the page's address once the server listens.
    """
    tables = read_tables(case_path)
    if height is None:
        case = page_case(tables)
        height = f"{2 * case.silo.span:g}"
    server = make_server(tables, height, port=port, verbose=verbose)
    try:
        ready(f"http://{HOST}:{server.server_address[1]}/")
        server.serve_forever()
    finally:
        server.server_close()
