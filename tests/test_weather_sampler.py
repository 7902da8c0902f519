"""The per-episode training weather sampler."""

import pytest
import torch

from scmarl.crop.kc import series_kc
from scmarl.settings.crop import CropSchedule, SeasonalRamp
from scmarl.weather.sampler import (
    GENERATED_SEASON,
    ObservationNoise,
    SamplerConfig,
    TrainingWeatherSampler,
)
from scmarl.weather.seasons import TRAINING_SEASONS, find_weather_dir, load_seasons

DATA_DIR = find_weather_dir(required=False)
needs_data = pytest.mark.skipif(DATA_DIR is None, reason="weather data folder not found")


def gen(seed):
    return torch.Generator().manual_seed(seed)


@pytest.fixture(scope="module")
def generated():
    return TrainingWeatherSampler(SamplerConfig(source="generated"))


@pytest.fixture(scope="module")
def training():
    if DATA_DIR is None:
        pytest.skip("weather data folder not found")
    return load_seasons(TRAINING_SEASONS, root=DATA_DIR)


def assert_batches_equal(a, b):
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)


def test_shapes_and_dtypes(generated):
    b = generated.sample(5, gen(0))
    for name in (
        "rain_mm",
        "et0_mm",
        "kc",
        "rooting_depth_m",
        "canopy_fraction",
        "tavg_c",
        "obs_rain_mm",
        "obs_et0_mm",
        "obs_kc",
    ):
        t = getattr(b, name)
        assert t.shape == (5, 31) and t.dtype == torch.float64, name
    assert b.day_of_year.dtype == torch.int64
    assert torch.equal(
        b.day_of_year[:, 1:] - b.day_of_year[:, :-1], torch.ones(5, 30, dtype=torch.int64)
    )
    assert (b.season == GENERATED_SEASON).all()
    assert (b.rooting_depth_m == 0.5).all() and (b.canopy_fraction == 1.0).all()


def test_same_seed_same_batch_different_seed_differs(generated):
    assert_batches_equal(generated.sample(8, gen(1)), generated.sample(8, gen(1)))
    a, c = generated.sample(8, gen(1)), generated.sample(8, gen(2))
    assert not torch.equal(a.rain_mm, c.rain_mm) and not torch.equal(a.et0_mm, c.et0_mm)


def test_uniform_et0_range(generated):
    b = generated.sample(256, gen(3))
    assert (b.et0_mm >= 1.04).all() and (b.et0_mm <= 9.0).all()
    assert float(b.et0_mm.min()) < 1.3 and float(b.et0_mm.max()) > 8.7


def test_observation_noise_on_and_off():
    on = TrainingWeatherSampler(SamplerConfig(source="generated")).sample(64, gen(4))
    assert not torch.equal(on.obs_et0_mm, on.et0_mm)
    assert not torch.equal(on.obs_kc, on.kc)
    wet = on.rain_mm > 0
    assert not torch.equal(on.obs_rain_mm[wet], on.rain_mm[wet])
    assert (on.obs_rain_mm[~wet] == 0).all()
    assert (on.obs_rain_mm >= 0).all() and (on.obs_et0_mm >= 0).all() and (on.obs_kc >= 0).all()
    rel = on.obs_et0_mm / on.et0_mm - 1
    assert float(rel.mean()) == pytest.approx(0.0, abs=0.01)
    assert float(rel.std()) == pytest.approx(0.10, rel=0.1)
    assert float((on.obs_kc - on.kc).std()) == pytest.approx(0.02, rel=0.1)
    off = TrainingWeatherSampler(
        SamplerConfig(source="generated", noise=ObservationNoise.off())
    ).sample(64, gen(4))
    assert torch.equal(off.obs_et0_mm, off.et0_mm)
    assert torch.equal(off.obs_kc, off.kc)
    assert torch.equal(off.obs_rain_mm, off.rain_mm)


def test_config_validation_and_options():
    with pytest.raises(ValueError, match="source"):
        SamplerConfig(source="file")
    with pytest.raises(ValueError, match="et0_mode"):
        SamplerConfig(et0_mode="random")
    with pytest.raises(ValueError, match="exceeds the season length"):
        TrainingWeatherSampler(SamplerConfig(source="generated", window_days=153))
    ramp = CropSchedule(rooting_depth_m=SeasonalRamp.between_dates((5, 1), 0.1, (7, 1), 0.5))
    s = TrainingWeatherSampler(
        SamplerConfig(source="generated", window_days=10, schedule=ramp),
        dtype=torch.float32,
    )
    b = s.sample(3, gen(5))
    assert b.kc.shape == (3, 11) and b.kc.dtype == torch.float32
    assert ((b.rooting_depth_m >= 0.1 - 1e-6) & (b.rooting_depth_m <= 0.5 + 1e-6)).all()


@needs_data
def test_historical_windows_match_the_seasons(training):
    s = TrainingWeatherSampler(
        SamplerConfig(source="historical", et0_mode="season", noise=ObservationNoise.off()),
        seasons=training,
    )
    assert s.n_historical == 20
    b = s.sample(32, gen(6))
    for i in range(32):
        k, st = int(b.season[i]), int(b.start_index[i])
        season = training[k]
        sl = slice(st, st + 31)
        assert torch.equal(b.rain_mm[i], torch.tensor(season.precip_mm[sl]))
        assert torch.equal(b.et0_mm[i], torch.tensor(season.et0_mm[sl]))
        assert torch.allclose(b.kc[i], series_kc(season)[sl])
        assert int(b.day_of_year[i, 0]) == int(season.day_of_year[st])


@needs_data
def test_auto_source_uses_training_seasons_and_mixed_mixes():
    s = TrainingWeatherSampler()
    assert s.source == "historical" and s.n_historical == len(TRAINING_SEASONS)
    assert all("2022" not in n and "Edmonton" not in n for n in s.season_names)
    m = TrainingWeatherSampler(SamplerConfig(source="mixed", generated_fraction=0.5))
    b = m.sample(400, gen(7))
    frac = float((b.season == GENERATED_SEASON).double().mean())
    assert 0.4 < frac < 0.6
