"""
map_server maps (a YAML plus an image) read into occupancy grids, as nav2_map_server does.

A map_server YAML has the keys::

    image: map.pgm            # required; relative to the YAML's folder unless absolute
    resolution: 0.05          # required; metres per pixel
    origin: [x, y, yaw]       # required; pose of the lower-left pixel's outer corner
    negate: 0                 # required; 0/1 or false/true: dark pixels are free when set
    occupied_thresh: 0.65     # required; in [0, 1]
    free_thresh: 0.25         # required; in [0, 1], not above occupied_thresh
    mode: trinary             # optional: trinary (default), scale or raw

Other keys are ignored, as map_server ignores them. The image is decoded with Pillow (any format
it reads: PGM/PPM, PNG, BMP, ...) and converted pixel by pixel with nav2_map_server's rules:

- ``shade`` is the mean of the red, green and blue channels (grey images count as three equal
  channels) on the 16-bit quantum scale map_server's image library uses; in ``trinary`` mode an
  image with alpha also averages in the alpha channel (opaque = bright). ``occ = shade`` when
  ``negate`` is set, else ``1 - shade``.
- ``trinary``: ``occ > occupied_thresh`` is occupied (100), ``occ < free_thresh`` free (0), else
  unknown (-1).
- ``scale``: a pixel that is not fully opaque is unknown; otherwise as trinary, except that values
  between the thresholds become ``rint(100 * (occ - free_thresh) / (occupied_thresh -
  free_thresh))``.
- ``raw``: ``round(255 * shade)`` if it is in 0..100, else unknown.

Image row 0 is the top of the map: the grid is flipped so that row 0 is at the origin, as in
``nav_msgs/msg/OccupancyGrid``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import os
from pathlib import Path
from typing import Any
import warnings

import numpy as np

from .occupancy_grid import MAX_GRID_CELLS, UNKNOWN
from .text_files import first_content_line, load_yaml, read_text
from ..errors import InvalidMapError

__all__ = [
    'MAP_MODES',
    'MAP_SERVER_KEYS',
    'MAX_IMAGE_BYTES',
    'MapServerYaml',
    'OccupancyGridMap',
    'image_to_occupancy',
    'is_map_server_yaml',
    'load_occupancy_grid',
    'grid_from_yaml_data',
    'parse_map_server_yaml',
]

#: Values of the ``mode`` key.
MAP_MODES = ('trinary', 'scale', 'raw')
#: Keys map_server reads (the first six are required).
MAP_SERVER_KEYS = ('image', 'resolution', 'origin', 'negate', 'occupied_thresh', 'free_thresh',
                   'mode')
#: Largest image file read (bytes): an uncompressed 16-bit RGB image of MAX_GRID_CELLS pixels.
MAX_IMAGE_BYTES = 6 * MAX_GRID_CELLS + 4096

# map_server's image library works on 16-bit quanta: an 8-bit channel value v is v * 257.
_QUANTUM_MAX = 65535.0
_QUANTUM_PER_8BIT = 257.0
_OCCUPIED = 100
_FREE = 0


@dataclass(frozen=True)
class MapServerYaml:
    """The checked content of a map_server YAML (see the module docstring for the keys)."""

    image: str
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str = 'trinary'


@dataclass(frozen=True, eq=False)  # eq=False: comparing ndarray fields would raise
class OccupancyGridMap:
    """
    An occupancy grid with its placement, as ``nav_msgs/msg/OccupancyGrid`` carries it.

    Attributes
    ----------
    cells:
        (height, width) int8: 0..100 occupancy, -1 unknown; row 0 at the origin.
    resolution:
        Cell size (m).
    origin:
        ``(x, y, yaw)`` of the outer corner of cell (0, 0).
    frame_id:
        Frame the origin is given in.
    source:
        Where the grid came from (for messages).

    """

    cells: np.ndarray
    resolution: float
    origin: tuple[float, float, float]
    frame_id: str = 'map'
    source: str = '<grid>'


def _fail(source: str, where: str | None, problem: str):
    parts = [source] + ([where] if where else []) + [problem]
    raise InvalidMapError(': '.join(parts).replace('\n', ' '))


def _real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value)


def is_map_server_yaml(data: Any) -> bool:
    """Return True for parsed YAML that is a map_server map (a mapping with an ``image`` key)."""
    return isinstance(data, dict) and 'image' in data


def parse_map_server_yaml(data: Any, source: str = '<map>') -> MapServerYaml:
    """
    Check parsed map_server YAML and return its fields; the image path is left as written.

    Raises :class:`InvalidMapError` naming ``source`` and the offending key.
    """
    if not isinstance(data, dict):
        _fail(source, None, 'expected a mapping with the map_server keys')
    missing = [key for key in MAP_SERVER_KEYS[:6] if key not in data]
    if missing:
        _fail(source, None, f'map_server YAML without {", ".join(map(repr, missing))}')
    image = data['image']
    if not isinstance(image, str) or not image.strip():
        _fail(source, 'image', f'expected a file name, got {image!r:.60}')
    resolution = data['resolution']
    if not (_real(resolution) and resolution > 0):
        _fail(source, 'resolution', f'expected a finite number > 0, got {resolution!r:.60}')
    origin = data['origin']
    if not (isinstance(origin, list) and len(origin) == 3 and all(map(_real, origin))):
        _fail(source, 'origin', f'expected [x, y, yaw] (3 finite numbers), got {origin!r:.60}')
    negate = data['negate']
    if negate not in (0, 1) or isinstance(negate, float):  # 0, 1, false, true
        _fail(source, 'negate', f'expected 0 or 1 (or false/true), got {negate!r:.60}')
    thresholds = {}
    for key in ('occupied_thresh', 'free_thresh'):
        value = data[key]
        if not (_real(value) and 0.0 <= value <= 1.0):
            _fail(source, key, f'expected a number in [0, 1], got {value!r:.60}')
        thresholds[key] = float(value)
    if thresholds['free_thresh'] > thresholds['occupied_thresh']:
        _fail(source, 'free_thresh', f'{thresholds["free_thresh"]} is above occupied_thresh '
                                     f'{thresholds["occupied_thresh"]}')
    mode = data.get('mode', 'trinary')
    if mode not in MAP_MODES:
        _fail(source, 'mode', f'expected one of {", ".join(MAP_MODES)}, got {mode!r:.60}')
    if mode == 'scale' and thresholds['free_thresh'] == thresholds['occupied_thresh']:
        _fail(source, 'free_thresh', 'mode scale needs free_thresh below occupied_thresh')
    return MapServerYaml(image=image, resolution=float(resolution),
                         origin=tuple(float(v) for v in origin), negate=bool(negate),
                         occupied_thresh=thresholds['occupied_thresh'],
                         free_thresh=thresholds['free_thresh'], mode=mode)


def _channel_sums(image) -> tuple[np.ndarray, int, float, np.ndarray | None]:
    """
    ``(sum of colour channels, channel count, quanta per unit, alpha or None)`` of an image.

    Grey images count as three equal channels (what map_server's image library reports).
    """
    mode = image.mode
    if mode in ('I', 'I;16', 'I;16B', 'I;16L', 'I;16N'):  # 16-bit grey
        grey = np.clip(np.asarray(image, dtype=np.int64), 0, int(_QUANTUM_MAX))
        return 3 * grey, 3, 1.0, None
    if mode == 'F':
        raise ValueError('floating-point images are not supported')
    if mode in ('1', 'L'):
        grey = np.asarray(image.convert('L'), dtype=np.int32)
        return 3 * grey, 3, _QUANTUM_PER_8BIT, None
    if mode in ('LA', 'La'):
        pixels = np.asarray(image.convert('LA'), dtype=np.int32)
        return 3 * pixels[..., 0], 3, _QUANTUM_PER_8BIT, pixels[..., 1]
    if mode in ('RGBA', 'RGBa', 'PA') or (mode == 'P' and 'transparency' in image.info):
        pixels = np.asarray(image.convert('RGBA'), dtype=np.int32)
        return pixels[..., :3].sum(axis=2), 3, _QUANTUM_PER_8BIT, pixels[..., 3]
    pixels = np.asarray(image.convert('RGB'), dtype=np.int32)
    return pixels.sum(axis=2), 3, _QUANTUM_PER_8BIT, None


def _lookup(sums: np.ndarray, channels: int, quanta: float, spec: MapServerYaml) -> np.ndarray:
    """Occupancy of every possible channel sum, computed in double as map_server does."""
    top = int(sums.max()) if sums.size else 0
    total = np.arange(top + 1, dtype=np.float64) * quanta
    shade = (total / channels) / _QUANTUM_MAX
    occ = shade if spec.negate else 1.0 - shade
    if spec.mode == 'raw':
        percent = np.round(shade * 255.0)
        return np.where((percent >= _FREE) & (percent <= _OCCUPIED), percent,
                        UNKNOWN).astype(np.int8)
    table = np.full(top + 1, UNKNOWN, dtype=np.int8)
    if spec.mode == 'scale':
        between = (occ >= spec.free_thresh) & (occ <= spec.occupied_thresh)
        scaled = np.rint((occ - spec.free_thresh)
                         / (spec.occupied_thresh - spec.free_thresh) * 100.0)
        table[between] = scaled[between].astype(np.int8)
    table[occ < spec.free_thresh] = _FREE
    table[spec.occupied_thresh < occ] = _OCCUPIED
    return table


def image_to_occupancy(image, spec: MapServerYaml) -> np.ndarray:
    """
    Convert a Pillow image to a (height, width) int8 grid, row 0 at the bottom.

    Follows nav2_map_server's pixel rules for ``spec.mode`` (see the module docstring).
    """
    sums, channels, quanta, alpha = _channel_sums(image)
    if spec.mode == 'trinary' and alpha is not None:
        sums = sums + alpha  # alpha averaged in as a fourth channel
        channels += 1
    cells = _lookup(sums, channels, quanta, spec)[sums]
    if spec.mode == 'scale' and alpha is not None:
        cells[alpha != 255] = UNKNOWN
    return np.ascontiguousarray(cells[::-1])


def _read_image(path: str, source: str):
    """Open an image with Pillow, refusing files or pixel counts beyond the grid limits."""
    from PIL import Image, UnidentifiedImageError

    try:
        size = os.stat(path).st_size
    except FileNotFoundError:
        _fail(source, 'image', f'{path}: no such file')
    except OSError as exc:
        _fail(source, 'image', f'{path}: cannot read: {exc.strerror or exc}')
    if not os.path.isfile(path):
        _fail(source, 'image', f'{path}: not a regular file')
    if size > MAX_IMAGE_BYTES:
        _fail(source, 'image', f'{path}: {size} bytes, more than the limit of '
                               f'{MAX_IMAGE_BYTES} bytes')
    try:
        # Pillow warns about images beyond its own pixel limit (and refuses twice as many):
        # ours is lower and checked below, with one error line instead of a warning's two.
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', Image.DecompressionBombWarning)
            image = Image.open(path)
    except Image.DecompressionBombError:
        _fail(source, 'image', f'{path}: more pixels than the limit of {MAX_GRID_CELLS}')
    except UnidentifiedImageError as exc:
        _fail(source, 'image', f'{path}: not an image Pillow can read ({exc})')
    except OSError as exc:
        _fail(source, 'image', f'{path}: cannot read: {exc.strerror or exc}')
    with image:
        width, height = image.size
        if width * height > MAX_GRID_CELLS:
            _fail(source, 'image', f'{path}: {width}x{height} pixels, more than the limit of '
                                   f'{MAX_GRID_CELLS} pixels')
        if width == 0 or height == 0:
            _fail(source, 'image', f'{path}: empty image ({width}x{height})')
        try:
            with warnings.catch_warnings():
                warnings.simplefilter('ignore', Image.DecompressionBombWarning)
                image.load()
        except (OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
            _fail(source, 'image', f'{path}: cannot decode: {exc}')
        return image.copy()


def load_occupancy_grid(path: str | os.PathLike) -> OccupancyGridMap:
    """
    Read a map_server YAML and its image into an :class:`OccupancyGridMap` (frame ``map``).

    Raises :class:`InvalidMapError` whose message starts with the path.
    """
    source, text = read_text(path, InvalidMapError)
    data = None
    if not first_content_line(text).startswith('['):  # not a CTU text map
        data = load_yaml(text, source, InvalidMapError)
    if not is_map_server_yaml(data):
        _fail(source, None, "not a map_server map (a YAML with an 'image' key)")
    return grid_from_yaml_data(data, source)


def grid_from_yaml_data(data: Any, source: str) -> OccupancyGridMap:
    """Read the image named by parsed map_server YAML (``source`` is the YAML's path)."""
    spec = parse_map_server_yaml(data, source)
    image_path = spec.image
    if not os.path.isabs(image_path):
        image_path = os.path.join(os.path.dirname(source), image_path)
    image = _read_image(os.fspath(Path(image_path)), source)
    try:
        cells = image_to_occupancy(image, spec)
    except ValueError as exc:
        _fail(source, 'image', f'{image_path}: {exc}')
    return OccupancyGridMap(cells=cells, resolution=spec.resolution, origin=spec.origin,
                            frame_id='map', source=source)
