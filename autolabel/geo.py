"""WGS84 <-> a local metric frame, through one reused pyproj Transformer.

The local frame is either an east-north-up tangent plane at a datum, or a projected CRS the
user names (e.g. ``EPSG:25832``). Headings measured against true north are turned into the
local frame's yaw by `LocalFrame.local_yaw`, which accounts for grid convergence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS, Geod, Transformer
from pyproj.enums import TransformDirection
from pyproj.exceptions import CRSError, ProjError

from autolabel.errors import GeoError

F64 = NDArray[np.float64]
_GEOD = Geod(ellps="WGS84")


@dataclass(frozen=True)
class LocalFrame:
    """A local metric frame: ENU at a datum (`crs` None) or a projected CRS (`crs` given)."""

    datum: tuple[float, float, float] | None = None
    """(lat_deg, lon_deg, alt_m) of the ENU origin."""
    crs: str | None = None
    """A projected CRS understood by pyproj, such as 'EPSG:25832'."""
    _transformer: Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if (self.datum is None) == (self.crs is None):
            raise ValueError("give exactly one of datum or crs")
        if self.datum is not None:
            lat, lon, alt = self.datum
            if not (-90 <= lat <= 90 and -180 <= lon <= 360):
                raise GeoError(f"datum lat {lat}, lon {lon}: not a valid WGS84 position")
            pipeline = (
                "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                "+step +proj=cart +ellps=WGS84 "
                f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat!r} +lon_0={lon!r} +h_0={alt!r}"
            )
            transformer = Transformer.from_pipeline(pipeline)
        else:
            try:
                crs = CRS.from_user_input(self.crs)
            except CRSError as err:
                raise GeoError(f"unknown CRS {self.crs!r}: give e.g. 'EPSG:25832'") from err
            if not crs.is_projected:
                raise GeoError(f"CRS {self.crs!r} is not projected (metric); give e.g. a UTM zone")
            transformer = Transformer.from_crs("EPSG:4979", crs, always_xy=True)
        object.__setattr__(self, "_transformer", transformer)

    @classmethod
    def enu(cls, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> LocalFrame:
        """Return the ENU tangent plane at a datum."""
        return cls(datum=(float(lat_deg), float(lon_deg), float(alt_m)))

    @classmethod
    def projected(cls, crs: str) -> LocalFrame:
        """Return the frame of a projected CRS."""
        return cls(crs=crs)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able description (stored in dataset.json)."""
        if self.datum is not None:
            lat, lon, alt = self.datum
            return {"kind": "enu", "lat_deg": lat, "lon_deg": lon, "alt_m": alt}
        return {"kind": "crs", "crs": self.crs}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LocalFrame:
        """Inverse of `to_dict`."""
        if data.get("kind") == "enu":
            return cls.enu(data["lat_deg"], data["lon_deg"], data.get("alt_m", 0.0))
        if data.get("kind") == "crs":
            return cls.projected(data["crs"])
        raise GeoError(f"unknown local frame description {data!r}")

    def to_local(self, lat: ArrayLike, lon: ArrayLike, alt: ArrayLike = 0.0) -> F64:
        """Return (N, 3) local x, y, z (m) of WGS84 positions (degrees, metres)."""
        lat_a, lon_a, alt_a = np.broadcast_arrays(
            *(np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (lat, lon, alt))
        )
        try:
            x, y, z = self._transformer.transform(lon_a, lat_a, alt_a, errcheck=True)
        except ProjError as err:
            raise GeoError(f"cannot convert positions to the local frame: {err}") from err
        return np.stack([x, y, z], axis=-1)

    def to_wgs84(self, xyz: ArrayLike) -> F64:
        """Return (N, 3) lat_deg, lon_deg, alt_m of local (N, 3) positions."""
        p = np.atleast_2d(np.asarray(xyz, dtype=np.float64))
        lon, lat, alt = self._transformer.transform(
            p[:, 0], p[:, 1], p[:, 2], direction=TransformDirection.INVERSE
        )
        return np.stack([lat, lon, alt], axis=-1)

    def local_yaw(self, lat: ArrayLike, lon: ArrayLike, yaw_enu: ArrayLike) -> F64:
        """Return local-frame yaw (rad) of headings given as true-ENU yaw at positions.

        `yaw_enu` is counter-clockwise from true east at each position (90 deg minus the
        heading clockwise from true north). In a projected CRS, grid north differs from true
        north by the meridian convergence; this measures it exactly by projecting a 1 m
        geodesic step along the heading.
        """
        lat_a, lon_a, yaw_a = np.broadcast_arrays(
            *(np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (lat, lon, yaw_enu))
        )
        azimuth = 90.0 - np.degrees(yaw_a)
        lon2, lat2, _ = _GEOD.fwd(lon_a, lat_a, azimuth, np.ones_like(lat_a))
        a = self.to_local(lat_a, lon_a, 0.0)
        b = self.to_local(lat2, lon2, 0.0)
        return np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])
