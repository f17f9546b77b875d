import dataclasses
import json
import subprocess
import sys

import pytest

from bench import config
from bench.config import RunConfig, resolve, validate
from bench.errors import ConfigError, RegistryError
from bench.registry import METHODS, Registry
from tests.helpers import REPO, bench


def test_version_and_help():
    out = bench("--version")
    assert out.returncode == 0 and out.stdout.startswith("viewbench ")
    out = bench("--help")
    assert out.returncode == 0 and "run" in out.stdout and "sweep" in out.stdout


def test_ls_lists_every_registered_method_and_family_without_importing_frameworks():
    code = ("import sys; from bench.cli import main; main(['ls']);"
            "print('LOADED', 'torch' in sys.modules, 'jax' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    for name in METHODS.names() + ["aeroplane", "car", "chair", "octahedron", "smoke",
                                   "default", "paper"]:
        assert f"  {name} " in out.stdout
    assert "LOADED False False" in out.stdout


def test_unknown_name_lists_known_names_and_closest_match():
    with pytest.raises(RegistryError) as err:
        METHODS.entry("regresion")
    assert "did you mean 'regression'" in str(err.value) and "mean_teacher" in str(err.value)
    out = bench("run", "--method", "ourz", "--profile", "smoke")
    assert out.returncode == 2 and "did you mean 'ours'" in out.stderr


def test_duplicate_registration_fails():
    registry = Registry("thing")
    registry.add("a", "x:y", "first")
    with pytest.raises(RegistryError, match="already registered"):
        registry.add("a", "x:z", "second")


def test_import_datasets_is_not_ours():
    out = subprocess.run([sys.executable, "-c",
                          "import importlib.util as u; s = u.find_spec('datasets');"
                          "print(s.origin if s else None)"],
                         capture_output=True, text=True, cwd="/")
    assert str(REPO) not in out.stdout


def test_precedence_defaults_profile_file_flags(tmp_path):
    assert resolve({}).max_steps == config.PROFILES["default"]["max_steps"]
    assert resolve({"profile": "smoke"}).width == config.PROFILES["smoke"]["width"]
    file = tmp_path / "run.toml"
    file.write_text('profile = "smoke"\nwidth = 6\nlr = 0.01\n[method]\nema = 0.9\n')
    from_file = resolve({}, str(file))
    assert (from_file.profile, from_file.width, from_file.lr) == ("smoke", 6, 0.01)
    assert dict(from_file.method_options) == {"ema": 0.9}
    flags = resolve({"width": 8, "lr": None}, str(file))
    assert (flags.width, flags.lr) == (8, 0.01)
    # a method tuned to its own learning rate gets it, unless --lr or a file sets one
    assert (resolve({"method": "ours"}).lr, resolve({"method": "regression"}).lr) == \
        (3e-3, 1e-3)
    assert (resolve({"method": "ours"}, str(file)).lr, resolve({"method": "ours", "lr": 0.02})
            .lr) == (0.01, 0.02)
    file.write_text('method = "regression"\n')  # a name names the method, a table its options
    assert (resolve({}, str(file)).method, resolve({}, str(file)).method_options) == \
        ("regression", ())
    with pytest.raises(ConfigError, match="unknown config key"):
        resolve({"nonsense": 1})
    with pytest.raises(ConfigError, match="unknown profile"):
        resolve({"profile": "huge"})


def test_print_config_shows_the_resolved_config():
    out = bench("run", "--method", "regression", "--profile", "smoke", "--width", "6",
                "--set", "x=1", "--print-config")
    assert out.returncode == 0, out.stderr
    shown = json.loads(out.stdout)
    assert shown["width"] == 6 and shown["profile"] == "smoke" and shown["dataset"] == "smoke"
    assert shown["method_options"] == {"x": 1}


@pytest.mark.parametrize("args, message", [
    (["--labels", "150"], "percentage"),
    (["--labels", "-1"], "percentage"),
    (["--labels", "0", "--method", "regression"], "not supported"),
    (["--category", "boat"], "no category 'boat'"),
    (["--lam", "lots"], "lam must be"),
    (["--set", "lam=lots"], "lam must be"),
    (["--set", "nonsense=1", "--method", "mean_teacher"], "unknown option 'nonsense'"),
    (["--set", "consistency=abc", "--method", "mean_teacher"], "takes a number"),
    (["--set", "points=2.5"], "takes an integer"),
    (["--lam", "1", "--method", "regression"], "unknown option 'lam'"),
    (["--views", "99"], "exceeds"),
    (["--lr-drop-factor", "1.5"], "--lr-drop-factor"),
    (["--lr-drops", "-1"], "--lr-drops"),
    (["--patience", "0"], "patience"),
])
def test_bad_run_values_exit_2_before_any_work(args, message, capsys):
    from bench.cli import main

    assert main(["run", "--profile", "smoke", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_lambda_auto_and_its_per_batch_weight():
    from methods.ours_options import paper_lambda, recon_weight

    assert paper_lambda("auto", 10, 90) == pytest.approx(10 / 90)
    assert paper_lambda("2*auto", 10, 90) == pytest.approx(20 / 90)
    assert paper_lambda("auto", 100, 0) == 1.0
    assert recon_weight("auto", 10, 90) == pytest.approx(100 / 90)
    assert recon_weight("auto", 100, 0) == 1.0
    assert recon_weight("0", 10, 90) == 0.0
    assert recon_weight("auto", 0, 100) == 1.0  # unsupervised: reconstruction only


def test_lam_is_a_method_option_set_by_flag_file_or_set(tmp_path):
    cfg = resolve({"lam": "3*auto"})
    assert dict(cfg.method_options) == {"lam": "3*auto"}
    assert not hasattr(cfg, "lam")
    toml = tmp_path / "run.toml"
    toml.write_text('[method]\nlam = "0.5"\n')
    assert dict(resolve({}, str(toml)).method_options) == {"lam": "0.5"}
    assert dict(resolve({"lam": "2"}, str(toml)).method_options) == {"lam": "2"}  # flag wins
    both = resolve({"lam": "2", "method_options": (("lam", "7"),)})
    assert dict(both.method_options) == {"lam": "7"}  # --set is the most specific


def test_profiles_set_scale_options_only_where_a_method_has_them():
    from bench.config import method_options
    from methods.mean_teacher import MeanTeacherOptions
    from methods.ours_options import OursOptions

    assert method_options(OursOptions, resolve({"profile": "smoke"})).points == 8
    assert method_options(OursOptions, resolve({"profile": "paper"})).points == 256
    assert method_options(OursOptions, resolve({"profile": "paper"})).recon_loss == "l2"
    mt = resolve({"profile": "smoke", "method": "mean_teacher"})
    assert method_options(MeanTeacherOptions, mt) == MeanTeacherOptions()


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(RunConfig)
                                  if f.metadata.get("choices")])
def test_a_setting_with_choices_refuses_any_other_value_naming_its_flag(name):
    cfg = dataclasses.replace(resolve({}), **{name: "bogus"})
    with pytest.raises(ConfigError, match=f"--{name.replace('_', '-')} must be one of"):
        validate(cfg)


def test_bench_ls_and_the_cell_identity_read_the_same_setting_facts():
    from bench.sweep.cells import NOT_IN_IDENTITY, cell_id

    out = bench("ls", "--json")
    settings = {s["name"]: s for s in json.loads(out.stdout)["settings"]}
    assert settings["select"]["choices"] == ["best", "last"]
    assert settings["width"]["valid"] == "in [1, 1024]"
    assert {n for n, s in settings.items() if not s["in_cell_identity"]} == set(NOT_IN_IDENTITY)
    cfg = resolve({})
    assert cell_id(dataclasses.replace(cfg, threads=3)) == cell_id(cfg)
    assert cell_id(dataclasses.replace(cfg, width=9)) != cell_id(cfg)
