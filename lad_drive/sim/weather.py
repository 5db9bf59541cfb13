"""LMDrive weather ids (0-20: 14 day presets, 7 night) -> CARLA-style ``WeatherParameters`` for the measurements.

The embedded world only renders day/night brightness; the parameters are recorded so the files look like CARLA's.
"""

from __future__ import annotations

from lad_drive.errors import ConfigError

NUM_WEATHERS = 21
NIGHT_FROM = 14  # ids 14..20 are LMDrive's night presets

# (cloudiness, precipitation, precipitation_deposits, wind_intensity, fog_density, wetness) per day preset family.
_DAY_PRESETS = (
    (5.0, 0.0, 0.0, 10.0, 2.0, 0.0),  # clear
    (60.0, 0.0, 0.0, 10.0, 3.0, 0.0),  # cloudy
    (30.0, 0.0, 50.0, 10.0, 3.0, 60.0),  # wet
    (60.0, 0.0, 50.0, 10.0, 3.0, 60.0),  # wet cloudy
    (30.0, 30.0, 50.0, 30.0, 3.0, 60.0),  # soft rain
    (60.0, 60.0, 60.0, 60.0, 3.0, 80.0),  # mid rain
    (90.0, 90.0, 90.0, 90.0, 7.0, 100.0),  # hard rain
)


def weather_parameters(weather_id: int) -> dict[str, float]:
    if not 0 <= int(weather_id) < NUM_WEATHERS:
        raise ConfigError(f"weather id {weather_id} outside 0..{NUM_WEATHERS - 1}")
    wid = int(weather_id)
    cloud, rain, deposits, wind, fog, wet = _DAY_PRESETS[wid % len(_DAY_PRESETS)]
    if wid >= NIGHT_FROM:
        sun_altitude = -80.0
    else:
        sun_altitude = 75.0 if wid < len(_DAY_PRESETS) else 15.0  # noon presets, then sunset presets
    return {
        "cloudiness": cloud, "precipitation": rain, "precipitation_deposits": deposits, "wind_intensity": wind,
        "sun_azimuth_angle": 0.0, "sun_altitude_angle": sun_altitude, "fog_density": fog, "fog_distance": 0.0,
        "wetness": wet,
    }
