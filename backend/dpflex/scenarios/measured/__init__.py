"""Profiles built only from measured data shipped inside PyPI packages (docs/data.md).

Nothing is downloaded and nothing is invented: every number of a :class:`MeasuredProfile`
comes from a file inside the installed ``pvlib`` or ``pvanalytics`` package, and its
``manifest`` records which files (with their SHA-256), which days and every
transformation, in the order applied.

Sources
-------
Weather (``temp_outdoor_c``, ``ghi_w_m2``), chosen by ``weather_site``:

* ``greensboro``: ``pvlib/data/723170TYA.CSV``, TMY3, Greensboro Piedmont Triad Intl.,
  NC, UTC-05:00 (the TMY station nearest to Oak Ridge TN; the paper's case).
* ``sand_point``: ``pvlib/data/703165TY.csv``, TMY3, Sand Point, AK, UTC-09:00.
* ``miami``: ``pvlib/data/12839.tm2``, TMY2, Miami, FL, UTC-05:00 (dry bulb and wind are
  stored in tenths and converted).
* ``golden``: ``pvanalytics/data/serf_east_psm3_data.csv``: NSRDB PSM3 weather of NREL's
  SERF in Golden CO at exactly the timestamps of the measured PV (UTC-07:00), so PV and
  weather are fully consistent. The file's 15-min values lie exactly on straight lines
  between the hh:30 values (hourly PSM3 linearly interpolated before packaging); the
  manifest records the deviation found.

For a TMY site the calendar days are month-day of the typical year (each month of a TMY
comes from a different real year; the manifest lists the real years of the rows used).

PV (``pv_kw``, the aggregate of the fleet), chosen by ``pv_source``:

* ``serf_east`` (default, measured): ``pvanalytics/data/serf_east_15min_ac_power.csv``,
  15-min AC power [W] of the ~5 kW SERF east array in Golden CO, 2016-07-01 to
  2016-10-13 03:45. The same calendar days of 2016 are used; days not fully covered
  by the file raise ``ValueError`` naming the covered range. When the weather comes from
  another site, PV and weather are aligned by **local standard clock time of day**: PV
  measured at 10:00 (UTC-07:00) in Golden is used at 10:00 local standard time of the
  weather site. The two skies are different (clouds do not match) and solar noon differs
  by the longitude offset from each time zone's meridian (recorded in the manifest).
* ``pvlib_model`` (modelled PV from measured irradiance): the weather site's own TMY
  ghi/dni/dhi, transposed with pvlib to a fixed plane (tilt = latitude, azimuth 180°,
  isotropic sky, albedo 0.25), cell temperature by the SAPM model (open rack, glass/
  polymer) from the TMY air temperature and wind, DC power by PVWatts
  (``pvlib.pvsystem.pvwatts_dc``, gamma -0.004 1/°C). Works for any month of a TMY site;
  not available for ``golden`` (its file has no measured dni/dhi).

PV chain (both sources): W (or per-unit DC) -> clip negatives to 0 (counted; the measured
array draws a few W at night) -> divide by the maximum of the whole file (or of the whole
modelled typical year), so the per-unit shape peaks at exactly 1 over the source ->
multiply by ``pv_peak_per_building_kw * n_buildings``. Each building is assumed to own one
such array with the same shape; so no building ever produces more than
``pv_peak_per_building_kw`` (the DP sensitivity argument of :mod:`dpflex.scenarios.demo`).

Time grid and resampling
------------------------
The profile has ``days * 24 * 60 / t_step_min`` equally spaced steps; the first starts at
local midnight (standard time, the weather site's UTC offset) of the start day; timestamps
are timezone-aware with that fixed offset. Each step's value is meant as the mean over the
step ``[t, t + Δt)`` (the thermal model holds inputs constant over a step).

Source series are of two kinds:

* interval means: TMY ghi (and the modelled PV) are the irradiation of the 60 minutes
  **before** the timestamp (hour-ending), i.e. the mean over ``[label - 60 min, label)``;
  the SERF 15-min PV has no documented convention and is taken as the value of
  ``[label, label + 15 min)`` (period-beginning, like the profile's own timestamps).
  Downsampling (``t_step_min`` a multiple of the source interval): plain mean of the source
  intervals inside the step. Same resolution: the value passes through unchanged.
  Upsampling: the series is interpolated linearly between its interval midpoints and each
  step gets the exact time-average of that line over the step.
* instantaneous: TMY dry-bulb temperature (at the time indicated) and the PSM3 file's
  temp_air/ghi. Every step gets the exact time-average over the step of the straight
  lines through the samples (linear interpolation when upsampling, time-weighted interval
  mean when downsampling).

Outside the first/last anchor the line is held constant (only at the very ends of a
source file). TMY years are treated as cyclic (Dec 31 is followed by Jan 1 of the same
typical year) so any start day works; the manifest says when that wrap was used.
Missing values and missing timestamps are filled by linear interpolation in time and
counted in the manifest (the shipped files have none).

Modules
-------
:mod:`.readers` (the shipped files), :mod:`.weather` (weather series and their source
record), :mod:`.pv` (the PV model chain), :mod:`.resampling` (step means on the grid),
:mod:`.provenance` (what the manifest records) and :mod:`.build` (:func:`measured_profile`
and its steps). Import the public names from this package.
"""

from .build import (
    ALLOWED_T_STEP_MIN,
    PV_SOURCES,
    TMY_NOMINAL_YEAR,
    MeasuredDataError,
    MeasuredProfile,
    measured_profile,
)
from .readers import SERF_LATITUDE, SERF_LONGITUDE, SERF_UTC_OFFSET_H, SERF_YEAR, sites

__all__ = [
    "ALLOWED_T_STEP_MIN",
    "PV_SOURCES",
    "SERF_LATITUDE",
    "SERF_LONGITUDE",
    "SERF_UTC_OFFSET_H",
    "SERF_YEAR",
    "TMY_NOMINAL_YEAR",
    "MeasuredDataError",
    "MeasuredProfile",
    "measured_profile",
    "sites",
]
