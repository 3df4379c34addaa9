"""Derive the built-in wind climatology from the FBHALETO radiosonde stations (run once, by a
developer; the product reads only the result, ``climatology.npz`` beside this file).

    python -m sitl_aircraft.data.wind.derive STATIONS_DIR

``STATIONS_DIR`` holds the fifteen ``sttn_deg*.mat`` files of the public repository
facebookarchive/FBHALETO (folder ``stations/``): radiosonde statistics of wind speed and
direction for every day of the year at six altitudes, 0-35 deg north and south
(docs/reference.md, "Wind climatology").  Kept: each station's latitude and longitude, the six
altitudes (m), the seven speed percentiles (0.25 ... 0.99), the speed at each (m/s, stored to
0.01 m/s) and the median-percentile direction converted to the direction the wind blows FROM
(deg, the file's angle is the direction it blows towards: the January jet over Srinagar, a
westerly, reads 92 deg there), by day of year (1 January first, 365 days).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).with_name("climatology.npz")


def derive(stations_dir: Path) -> Path:
    import scipy.io

    files = sorted(Path(stations_dir).glob("sttn_deg*.mat"))
    if len(files) != 15:
        raise SystemExit(f"derive: expected the 15 sttn_deg*.mat files in {stations_dir}, found {len(files)}")
    rows = []
    for f in files:
        s = scipy.io.loadmat(f, squeeze_me=True, struct_as_record=False)["tst_station"]
        rows.append(
            (
                float(s.lat),
                float(s.lon),
                str(s.name),
                np.asarray(s.wnd_mag, float),
                np.asarray(s.wnd_dir, float),
                np.asarray(s.alts, float),
                np.asarray(s.percs, float),
            )
        )
    rows.sort(key=lambda r: r[0])
    alts, percs = rows[0][5], rows[0][6]
    speed = np.stack([r[3] for r in rows])  # (station, day, percentile, altitude)
    from_deg = np.stack(
        [(r[4][:, 1, :] + 180.0) % 360.0 for r in rows]
    )  # (station, day, altitude): the median's direction
    np.savez_compressed(
        OUT,
        latitude_deg=np.array([r[0] for r in rows]),
        longitude_deg=np.array([r[1] for r in rows]),
        name=np.array([r[2] for r in rows]),
        altitude_m=alts,
        percentile=percs,
        speed_cms=np.round(speed * 100.0).astype(np.uint16),
        from_cdeg=np.round(from_deg * 100.0).astype(np.uint16) % 36000,
    )
    return OUT


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    print(derive(Path(sys.argv[1])))
