"""Settings of a run (issue 14): dotted keys onto the declared dataclasses, strict
values, --config then --set, ``bayestrack config`` round trips, and every method
parses its options the same strict way."""
import argparse
import dataclasses

import pytest
import yaml

from bayestrack.cli import main
from bayestrack.cli.options import resolve_settings
from bayestrack.errors import UsageError
from bayestrack.eval.comparison import method_settings, settings_columns
from bayestrack.methods import get_method
from bayestrack.models import (COUNTING_MODEL, ModelSpec, ObservationModel, PersonShape,
                               ScenePrior)
from bayestrack.settings import (Settings, apply_settings, parse_assignment,
                                 read_config_file, setting_paths)

METHODS = ["map", "batch", "rjmcmc", "ensemble", "pf", "pointcloud"]
MODEL_METHODS = METHODS[:-1]


def test_dotted_keys_reach_the_dataclasses():
    s = get_method("map").settings([("model.prior.beta", 0.5),
                                    ("model.observation.sigma", 0.03),
                                    ("model.shape.body_radius", 0.25),
                                    ("engine.dogleg.initial_radius", 0.2),
                                    ("engine.solver", "dogleg")])
    assert s.model == ModelSpec(PersonShape(body_radius=0.25),
                                ObservationModel(sigma=0.03, loss="robust"),  # map's
                                ScenePrior(beta=0.5))
    assert s.engine.dogleg.initial_radius == 0.2 and s.engine.solver == "dogleg"
    assert get_method("rjmcmc").settings([("engine.n_chains", 3)]).engine.n_chains == 3
    # a key may skip levels where the rest names one field only
    ens = get_method("ensemble").settings([("engine.max_iterations", 3), ("n_steps", 7)])
    assert ens.engine.map.dogleg.max_iterations == 3 and ens.engine.sampler.n_steps == 7
    with pytest.raises(UsageError, match="engine.map.dogleg.xtol.*engine.map.xtol"):
        get_method("ensemble").settings([("engine.xtol", 1e-3)])


def test_every_field_of_the_model_classes_is_a_key():
    """The resolver reads the dataclasses, so a field added to any of them is a key."""
    tree = get_method("map").default_settings()
    paths = {".".join(p) for p in setting_paths(tree)}
    for part, cls in (("shape", PersonShape), ("observation", ObservationModel),
                      ("prior", ScenePrior)):
        for f in dataclasses.fields(cls):
            assert f"model.{part}.{f.name}" in paths


@pytest.mark.parametrize("key, value, message", [
    ("engine.n_chains", 2.5, "expected int"),
    ("engine.n_chains", True, "expected int"),
    ("engine.n_chains", 0, "at least 1"),          # the class's own check
    ("model.observation.loss", 3, "expected str"),
    ("model.observation.loss", "cauchy", "gaussian"),
    ("model.observation.sigma", -1.0, "positive"),
    ("model.prior.count_rate", "many", "expected float"),
    ("model.prior.bogus", 1.0, "unknown setting"),
    ("engine.n_chain", 2, "unknown setting"),
    ("engine.n_chains.x", 2, "no sub-settings"),
])
def test_bad_keys_and_values_name_the_key(key, value, message):
    with pytest.raises(UsageError, match=message) as info:
        get_method("rjmcmc").settings([(key, value)])
    assert info.value.field == key


def test_values_are_read_as_yaml_and_widened_where_safe():
    assert parse_assignment("model.prior.beta=0.01") == ("model.prior.beta", 0.01)
    assert parse_assignment("engine.appearance= false") == ("engine.appearance", False)
    assert parse_assignment("engine.level=null") == ("engine.level", None)
    with pytest.raises(UsageError):
        parse_assignment("engine.level")
    s = get_method("pf").settings([("model.prior.beta", 1), ("engine.level", 2),
                                   ("engine.survival_rate", None)])
    assert isinstance(s.model.prior.beta, float) and s.model.prior.beta == 1.0
    assert s.engine.level == 2 and s.engine.filter.survival_rate is None
    pc = get_method("pointcloud").settings([("engine.bins", [4, 4, 2])])
    assert pc.engine.histogram.bins == (4, 4, 2)


def test_a_method_without_a_scene_model_has_no_model_keys():
    with pytest.raises(UsageError, match="no model settings"):
        get_method("pointcloud").settings([("model.prior.beta", 1.0)])


@pytest.mark.parametrize("name", METHODS)
def test_every_method_parses_options_strictly(name):
    """The same parser for every method: an unknown name is refused before anything
    runs (once rjmcmc silently ignored ``n_chain=2``)."""
    method = get_method(name)
    with pytest.raises(UsageError) as info:
        list(method.track(None, [0], n_chain=2))
    assert info.value.field == "n_chain"
    with pytest.raises(UsageError):
        list(method.count(None, [0], **{"engine.no_such_setting": 1}))


@pytest.mark.parametrize("command", ["detect", "track", "count", "compare"])
def test_unknown_key_on_the_command_line_exits_2_naming_it(command, tmp_path, capsys):
    argv = [command, str(tmp_path / "rec"), "--out", str(tmp_path / "out"),
            "--set", "model.prior.bogus=1"]
    argv += ["--methods", "map,rjmcmc"] if command == "compare" else ["--method", "map"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "model.prior.bogus" in err[0] and "Traceback" not in err[0]
    assert not (tmp_path / "out").exists()


def test_bad_value_on_the_command_line_exits_2(tmp_path, capsys):
    assert main(["track", str(tmp_path), "--method", "rjmcmc", "--out",
                 str(tmp_path / "o.csv"), "--set", "engine.n_chains=two"]) == 2
    assert "engine.n_chains" in capsys.readouterr().err


def _config(capsys, *argv) -> dict:
    assert main(["config", *argv]) == 0
    return yaml.safe_load(capsys.readouterr().out)


def test_config_file_then_set_in_order(tmp_path, capsys):
    path = tmp_path / "settings.yaml"
    path.write_text(yaml.safe_dump({"model": {"prior": {"beta": 0.2}},
                                    "engine": {"n_chains": 3, "thin": 4},
                                    "engine.burn_in": 50}))
    out = _config(capsys, "--method", "rjmcmc", "--config", str(path),
                  "--set", "engine.n_chains=5", "--set", "engine.n_chains=6")
    assert out["model"]["prior"]["beta"] == 0.2
    assert out["engine"]["n_chains"] == 6 and out["engine"]["thin"] == 4
    assert out["engine"]["burn_in"] == 50
    path.write_text("engine: {n_chains: 3, typo: 1}\n")
    assert main(["config", "--method", "rjmcmc", "--config", str(path)]) == 2
    assert "engine.typo" in capsys.readouterr().err


@pytest.mark.parametrize("name", METHODS)
def test_config_output_round_trips_through_config(name, tmp_path, capsys):
    assert main(["config", "--method", name]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "defaults.yaml"
    path.write_text(text)
    method = get_method(name)
    # (as dicts: the point-cloud tracker's manager is a mutable dataclass, equal by
    # identity of its gallery)
    assert apply_settings(method.default_settings(), read_config_file(path)).as_dict() == \
        method.default_settings().as_dict()
    assert main(["config", "--method", name, "--config", str(path)]) == 0
    assert capsys.readouterr().out == text


def test_model_defaults_are_declared_and_shown(capsys):
    """One posterior per run: map, batch and the ensemble share the common model with
    the robust loss (``MAP_MODEL``); rjmcmc declares the
    counting one with its own shape, hard core and noise at the reading
    (``RJMCMC_MODEL``), pf its own (``PF_MODEL``); the table's ``model`` column shows
    each method's differences."""
    from bayestrack.inference.map_engine import MAP_MODEL
    from bayestrack.inference.particle import PF_MODEL
    from bayestrack.inference.rjmcmc import RJMCMC_MODEL

    common = ModelSpec()
    assert get_method("map").default_settings().model == apply_settings(common,
                                                                        MAP_MODEL.items())
    assert get_method("batch").default_settings().model == \
        get_method("map").default_settings().model
    assert get_method("ensemble").default_settings().model == \
        get_method("map").default_settings().model
    counting = get_method("rjmcmc").default_settings()
    assert counting.model == apply_settings(apply_settings(common, COUNTING_MODEL.items()),
                                            RJMCMC_MODEL.items())
    assert get_method("pf").default_settings().model == apply_settings(common, PF_MODEL.items())
    assert counting.model.observation.loss == "robust" and counting.model.prior.beta == 1.0
    rj = settings_columns(get_method("rjmcmc"), counting)["model"]
    assert "observation.loss=robust observation.noise_at_reading=True prior.beta=1.0" in rj
    assert "prior.hard_core=0.4" in rj and "shape.girth_shorter_only=True" in rj
    assert settings_columns(get_method("map"), get_method("map").default_settings()
                            )["model"] == "observation.loss=robust"
    assert settings_columns(get_method("ensemble"), get_method("ensemble").default_settings()
                            )["model"] == "observation.loss=robust"
    text = (main(["config", "--method", "rjmcmc"]), capsys.readouterr().out)[1]
    assert "model.observation.loss=robust" in text.splitlines()[1]


def test_compare_applies_each_key_to_the_methods_that_have_it():
    methods = {m: get_method(m) for m in ("map", "rjmcmc")}
    resolved = method_settings(methods, [("engine.n_chains", 2), ("model.prior.beta", 0.3)])
    assert resolved["rjmcmc"].engine.n_chains == 2
    assert resolved["map"].engine == get_method("map").default_settings().engine
    assert resolved["map"].model.prior.beta == resolved["rjmcmc"].model.prior.beta == 0.3
    with pytest.raises(UsageError) as info:
        method_settings(methods, [("engine.nope", 1)])
    assert info.value.field == "engine.nope"


def test_resolved_settings_are_kept_for_the_sidecar(tmp_path):
    args = argparse.Namespace(config=None, settings=["model.prior.beta=0.3"])
    s = resolve_settings(args, get_method("map"))
    assert isinstance(s, Settings)
    assert args.resolved_settings["model"]["prior"]["beta"] == 0.3
    assert args.resolved_settings["engine"]["dogleg"] == \
        dataclasses.asdict(s.engine.dogleg)
