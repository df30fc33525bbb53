"""``smoothid identify MODEL DATA --config CFG --out DIR`` (issue 24): the same output set and
exit codes as ``smoothid check`` (0; 2 bad input in one line; 3 not converged or on a bound)."""

import json
import textwrap

import pytest

from smoothid.cli import main
from smoothid.identify.examples import NOISE, SHORT_PERIOD_TOML, short_period_case

N = 500


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    d = tmp_path_factory.mktemp("identify-cli")
    frame, _ = short_period_case(seed=3, samples=N)
    frame.to_csv(d / "flight.csv", index=False)
    (d / "short_period.toml").write_text(SHORT_PERIOD_TOML, encoding="utf-8")
    noise = "\n".join(f"{k} = {v!r}" for k, v in NOISE.items())
    (d / "cfg.toml").write_text(f'method = "output-error"\n[noise]\n{noise}\n', encoding="utf-8")
    return d


def _run(capsys, *args):
    code = main(list(map(str, args)))
    out, err = capsys.readouterr()
    return code, out, err


def test_a_toml_model_identified_into_one_output_set(case, capsys):
    out = case / "out"
    code, stdout, err = _run(capsys, "identify", case / "short_period.toml", case / "flight.csv", "--config",
                             case / "cfg.toml", "--out", out)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["parameters.json", "report.html", "smoothed.csv", "status.json"]
    params = json.loads((out / "parameters.json").read_text())
    assert params["method"] == "output-error" and set(params["parameters"]) >= {"Za", "Ma", "Mq", "Zde", "Mde"}
    assert params["command"].startswith("smoothid identify")
    assert json.loads((out / "status.json").read_text())["status"] == "ok"
    assert "Za" in stdout and "converged" in stdout


def test_a_python_model_on_a_bound_exits_3_with_the_outputs(case, capsys):
    (case / "model.py").write_text(textwrap.dedent('''
        from dataclasses import replace

        import smoothid
        from smoothid.identify.examples import short_period_model

        def model():
            lin = short_period_model()
            params = {**lin.parameters, "Za": smoothid.Parameter(-2.0, bounds=(-10.0, -1.5))}  # the truth, -1.2, is beyond
            return replace(lin, parameters=params).model()
    '''), encoding="utf-8")
    out = case / "bound"
    code, _, err = _run(capsys, "identify", case / "model.py", case / "flight.csv", "--config", case / "cfg.toml",
                        "--out", out)
    assert code == 3
    assert "Za = -1.5" in err and "bound" in err
    # piped, one line per pass, labelled as the result's passes are (issues 20 and 22)
    labels = json.loads((out / "parameters.json").read_text())["pass_labels"]
    lines = [ln for ln in err.splitlines() if ln.startswith("smoothid: pass ")]
    assert labels[:2] == ["identification", "bound"]
    assert [ln.split(", ", 1)[1].split(":", 1)[0] for ln in lines] == labels
    assert "held at them" in lines[1] and not any(ln.startswith("smoothid: iteration") for ln in err.splitlines())
    status = json.loads((out / "status.json").read_text())
    assert status["status"] == "at_bound" and status["exit_code"] == 3
    assert json.loads((out / "parameters.json").read_text())["parameters"]["Za"]["at_bound"] is True


def test_a_model_of_the_wrong_shape_is_one_line_and_exit_2(case, capsys):
    (case / "bad.py").write_text(textwrap.dedent('''
        import jax.numpy as jnp
        import smoothid

        def pitch(x, u, w, th, t):
            return jnp.array([x[1], th[0] * x[0], 0.0])

        model = smoothid.Model(states=["alpha", "q"], inputs=["de"], noises=["w_alpha"], outputs=["alpha_m"],
                               parameters={"Ma": -5.0}, dynamics=pitch,
                               measurement=lambda x, u, th, t: x[:1])
    '''), encoding="utf-8")
    code, _, err = _run(capsys, "identify", case / "bad.py", case / "flight.csv", "--out", case / "bad-out")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smoothid: error: ")
    assert "pitch" in lines[0] and "bad.py" in lines[0] and "returned shape (3,), expected (2,)" in lines[0]
    assert json.loads((case / "bad-out" / "status.json").read_text())["status"] == "failed"


@pytest.mark.parametrize("text, expected", [
    ("import numpy\nmodel = undefined_name\n", "running it failed at line 2 (NameError"),
    ("x = 1\n", "defines no `model`"),
])
def test_a_model_file_that_fails_is_one_line(case, capsys, text, expected):
    (case / "broken.py").write_text(text, encoding="utf-8")
    code, _, err = _run(capsys, "identify", case / "broken.py", case / "flight.csv", "--out", case / "b-out")
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1


def test_a_bad_configuration_key_is_one_line_with_the_fix(case, capsys):
    (case / "typo.toml").write_text('methd = "smoothing"\n', encoding="utf-8")
    code, _, err = _run(capsys, "identify", case / "short_period.toml", case / "flight.csv", "--config",
                        case / "typo.toml", "--out", case / "t-out")
    assert code == 2 and "unknown key 'methd'" in err and "did you mean 'method'" in err


def test_each_marginal_likelihood_round_is_one_line_matching_the_cost_history(case, capsys):
    """The smoothing method's marginal likelihood continues in rounds, each a pass of the cost
    history: piped, each is one line whose iterations and final cost are that pass's stretch of
    the history (its start first), labelled as the result labels it."""
    import re

    (case / "smoothing.toml").write_text("[noise]\n" + "\n".join(f"{k} = {v!r}" for k, v in NOISE.items()
                                                                if k.startswith("w_")) + "\n", encoding="utf-8")
    out = case / "smoothing"
    code, _, err = _run(capsys, "identify", case / "short_period.toml", case / "flight.csv", "--config",
                        case / "smoothing.toml", "--out", out)
    assert code == 0, err
    params = json.loads((out / "parameters.json").read_text())
    passes = re.findall(r"^smoothid: pass \d+, ([^:]+): (\d+) iterations?, final cost (\S+) ", err, re.M)
    assert [p[0] for p in passes] == params["pass_labels"] and "marginal likelihood" in params["pass_labels"]
    history, start = params["cost_history"], 0
    for _, iterations, cost in passes:
        start += int(iterations)
        assert cost == f"{history[start]:.6g}", (passes, history)
        start += 1
    assert start == len(history)
