"""Calibration v3 (issue 17): the prop/gain/VRS parameters per env, the opening schedule, the evidence's pool."""

import dataclasses

import numpy as np
import pytest

from flysquirrel.config.flight import plausible_drone
from flysquirrel.errors import ConfigError
from flysquirrel.experiments.calibration.compare import BatchPool, variant_flight
from flysquirrel.experiments.calibration.model import (
    PARAMS,
    PARAMS_V3,
    CellModel,
    apply_params,
    ensemble_model,
    theta_of,
)
from flysquirrel.experiments.calibration.posterior import members_model
from flysquirrel.experiments.calibration.prior import PRIORS_V3, check_priors
from flysquirrel.sim.flight import FlightModel

FLIGHT = plausible_drone()
MEMBER = {"vehicle.prop_thrust_coef": 0.095, "control.gain_scale": 0.7, "vehicle.vrs_depth": 0.25,
          "vehicle.motor_tau_s": 0.03, "aero.area_factor": 0.5}


def test_v3_priors_and_params():
    check_priors(PRIORS_V3, PARAMS_V3)
    assert len(PARAMS_V3) == 12 and any("gain" in p for p in PARAMS_V3)
    # the prop prior's median 0.11 at the plausible drone's loaded speed is 4.68 N per motor (test_rotor)
    assert FLIGHT.vehicle.thrust_max_n == pytest.approx(4.6807723, abs=1e-6)


def test_v3_at_delay_0_level_1_is_v2_opened_at_b():
    # the same physics through the two parameterizations: v2's thrust_max_n = the prop's derived one, and v3's
    # schedule at delay 0 s, level 1 = v2's "opened fully at B"
    v2 = CellModel(FLIGHT, batch_members=1, params=PARAMS).simulate(theta_of(FLIGHT, PARAMS)[None])["cells"]
    v3 = CellModel(FLIGHT, batch_members=1, params=PARAMS_V3).simulate(theta_of(FLIGHT, PARAMS_V3)[None])["cells"]
    np.testing.assert_allclose(v3, v2, atol=1e-5, rtol=0)


def test_v3_per_env_members_equal_their_configs():
    # per-env C_T, gain scale, VRS depth, lag, area factor (ensemble_model) = each member's own config, built by
    # the config path (FlightConfig derives f_max, ControlParams scales the gains, DynamicsParams the VRS depth)
    theta = np.stack([theta_of(FLIGHT, PARAMS_V3), theta_of(apply_params(FLIGHT, MEMBER), PARAMS_V3)])
    batched = CellModel(FLIGHT, batch_members=2, params=PARAMS_V3).simulate(theta)["cells"]
    member = apply_params(FLIGHT, MEMBER)
    assert member.vehicle.thrust_max_n == pytest.approx(4.6807723 * 0.095 / 0.11, abs=1e-6)
    single = CellModel(member, batch_members=1, params=PARAMS).simulate(theta_of(member, PARAMS)[None])["cells"]
    np.testing.assert_allclose(batched[1:], single, atol=1e-5, rtol=0)
    assert not np.allclose(batched[0], batched[1], atol=1e-2)  # the member differs from the base


def test_schedule_level_zero_gives_no_gain_and_the_delay_moves_it():
    theta = np.repeat(theta_of(FLIGHT, PARAMS_V3)[None], 3, axis=0)
    k_delay, k_level = PARAMS_V3.index("schedule.delay_s_T2.0"), PARAMS_V3.index("schedule.level_T2.0")
    theta[0, k_level : k_level + 3] = 0.0  # never opened: the opening drones fly the folded flight exactly
    theta[1, k_delay : k_delay + 3] = -0.2  # opened 0.2 s before B
    theta[2, k_delay] = 0.5 / 240.0  # half a control step later: the ramp, between the other two
    cells = CellModel(FLIGHT, batch_members=3, params=PARAMS_V3).simulate(theta)["cells"]
    np.testing.assert_array_equal(cells[0, 3:], np.zeros(3))
    assert not np.allclose(cells[1, 3:], cells[2, 3:], atol=1e-3)


def test_v3_configuration_errors():
    model = FlightModel.build(FLIGHT, (2.0,))
    theta = theta_of(FLIGHT, PARAMS_V3)[None]

    momentum = dataclasses.replace(FLIGHT, vehicle=dataclasses.replace(FLIGHT.vehicle, descent_model="momentum"))
    with pytest.raises(ConfigError, match="descent_model"):
        ensemble_model(model, momentum, theta, 1, PARAMS_V3)
    given = dataclasses.replace(FLIGHT, vehicle=dataclasses.replace(FLIGHT.vehicle, rotor_model="given"))
    with pytest.raises(ConfigError, match="rotor_model"):
        ensemble_model(model, given, theta, 1, PARAMS_V3)
    with pytest.raises(ConfigError, match="v2's parameters"):
        members_model(model, FLIGHT, [{"control.gain_scale": 0.8}], 1)
    assert variant_flight("mixer clip").control.mixer == "clip"
    assert variant_flight("CoG: vehicle").vehicle.wing_cog_reading == "vehicle"
    with pytest.raises(ConfigError, match="unknown variant"):
        variant_flight("gains free")


def test_batch_pool_evidence_of_a_gaussian():
    # L(x) = N(x1; 0.5, 0.05) N(x2; 0.5, 0.05) on the unit-square prior: Z = int L dx = 1 (the Gaussian's mass
    # inside [0, 1]^2 is 1 - 2e-23), log Z = 0. The pool evaluates each round of calls in one batch.
    import dynesty

    sigma = 0.05
    seen = []

    def evaluate(points: np.ndarray) -> np.ndarray:
        seen.append(len(points))
        z = (points - 0.5) / sigma
        return -0.5 * np.sum(z * z, axis=1) - 2 * np.log(sigma * np.sqrt(2 * np.pi))

    pool = BatchPool(evaluate)
    sampler = dynesty.NestedSampler(pool.loglike, lambda u: u, 2, nlive=100, bound="multi", sample="unif",
                                    pool=pool, queue_size=8, rstate=np.random.default_rng(1))
    sampler.run_nested(dlogz=0.1, print_progress=False)
    res = sampler.results
    assert abs(res.logz[-1]) < 3 * res.logzerr[-1] + 0.05
    assert pool.calls == sum(seen) and max(seen) > 1 and pool.batches < pool.calls  # batched


def test_calibrate_cli_v3_quick_with_chain_file(tmp_path, capsys):
    import json

    import emcee

    from flysquirrel.cli import main

    out, chain = tmp_path / "run", tmp_path / "chain.h5"
    # --quick with --model v3: 24 walkers (2 x 12) x 2 steps, 28 Sobol' sets (2 x 14), eager; control at 120 Hz
    argv = ["calibrate", "--model", "v3", "--quick", "--out", str(out), "--chain-file", str(chain),
            "--sim.control-hz", "120", "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.split("\nwritten:")[0])
    assert [r["param"] for r in summary["params"]] == list(PARAMS_V3)
    assert summary["sampler"]["model"] == "v3" and summary["sampler"]["samples"] == 24 * 2
    assert summary["likelihood"]["sigma_gain_m_s"] == 0.05
    assert emcee.backends.HDFBackend(str(chain), name="mcmc", read_only=True).get_chain().shape == (2, 24, 12)
    assert main(["calibrate", "--show", str(out / "posterior_thin.npz")]) == 0  # a v3 posterior file loads
    assert "control.gain_scale" in capsys.readouterr().out
    # v3 may not overwrite the defaults' source or its record yet (issue 17, item 6)
    assert main(["calibrate", "--model", "v3", "--quick", "--out", str(tmp_path / "r2"), "--package"]) == 2
    assert "item 6" in capsys.readouterr().err
