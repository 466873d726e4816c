"""The friction oracle: action_only / imu_ekf plus the PRIVILEGED friction under each foot, an
offline upper bound of what knowing the ground is worth."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from egoframe.errors import ArtifactError  # noqa: E402
from egoframe.testing.selfmodel import make_synthetic_dataset  # noqa: E402
from egoframe_baselines.config import ActionOnlyConfig, ImuEkfConfig  # noqa: E402
from egoframe_baselines.model import ActionOnlyModel, FrictionOracleImuModel, FrictionOracleModel  # noqa: E402


@pytest.fixture(scope="module")
def ground_ds(tmp_path_factory):
    return make_synthetic_dataset(tmp_path_factory.mktemp("g") / "ds", ground=True, episodes=20, steps=24)


def _r2(model, ds, rows):
    p, y = model.predict_rows(ds, rows), np.asarray(ds.motion[rows])
    return 1 - ((p - y) ** 2).sum(0) / ((y - y.mean(0)) ** 2).sum(0)


def test_knowing_the_ground_helps_where_the_ground_matters(ground_ds, one_torch_thread, tmp_path):
    ds = ground_ds
    ep = np.asarray(ds.episode)
    rows = np.arange(len(ds))
    train, val, test = rows[ep < 12], rows[(ep >= 12) & (ep < 15)], rows[ep >= 15]
    plain = ActionOnlyModel(ActionOnlyConfig(max_epochs=25))
    plain.fit(ds, train, val, seed=0)
    oracle = FrictionOracleModel(ActionOnlyConfig(max_epochs=25))
    oracle.fit(ds, train, val, seed=0)
    assert oracle.n_feet == 4
    assert _r2(oracle, ds, test).mean() > _r2(plain, ds, test).mean() + 0.03
    oracle.save(tmp_path / "o.pt")
    again = FrictionOracleModel.load(tmp_path / "o.pt")
    np.testing.assert_allclose(again.predict_rows(ds, test), oracle.predict_rows(ds, test), atol=1e-6)
    with pytest.raises(RuntimeError, match="offline"):
        again.observe(None, np.zeros(12))


def test_the_oracle_needs_data_on_a_ground_of_materials(tmp_path, one_torch_thread):
    ds = make_synthetic_dataset(tmp_path / "plain", episodes=4, steps=6)
    with pytest.raises(ArtifactError, match="without materials"):
        FrictionOracleImuModel(ImuEkfConfig(max_epochs=1)).fit(ds, np.arange(12), np.arange(12, 18), seed=0)


def test_the_oracles_are_never_controllers(tmp_path):
    """Their configs say offline_only: egoframe validate refuses mpc+<oracle>, and the default
    controller list leaves them out."""
    from egoframe.errors import ConfigError
    from egoframe.scenario import load_scenario
    from egoframe.stages.control import offline_only

    base = (__import__("pathlib").Path(__file__).parent.parent / "scenarios" / "forward_mixed.yaml").resolve()
    scn = load_scenario(base)
    assert offline_only(scn.models["friction_oracle"]) and offline_only(scn.models["friction_oracle_imu"])
    assert not offline_only(scn.models["imu_ekf"])
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"extends: {base}\nname: bad\nstages:\n  control:\n    controllers: [open_loop, mpc+friction_oracle_imu]\n")
    with pytest.raises(ConfigError, match="privileged"):
        load_scenario(bad)
