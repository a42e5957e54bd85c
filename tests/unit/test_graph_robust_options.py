"""Robust pose-graph settings out of their range are refused, not run: a zero GNC threshold divided
by zero, a negative switch prior switched correct closures off and reported "converged"."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from posekit.errors import ConfigError
from posekit.graph.robust import RobustOptions


@pytest.mark.parametrize("field, value, words", [
    ("gnc_c2", 0.0, "gnc_c2 must be a finite number > 0"),
    ("switch_prior", -1.0, "switch_prior must be a finite number > 0"),
    ("dcs_phi", math.nan, "dcs_phi must be a finite number > 0"),
    ("huber_delta", math.inf, "huber_delta must be a finite number > 0"),
    ("mm_null_scale", 1.0, "mm_null_scale must be a finite number > 0 and < 1"),
    ("gnc_mu_factor", 1.0, "gnc_mu_factor must be a finite number > 1"),
    ("accept_weight", 1.5, "accept_weight must be a finite number >= 0 and <= 1"),
    ("gnc_max_outer", 0, "gnc_max_outer must be a finite number >= 1"),
])
def test_out_of_range_settings_are_refused(field, value, words):
    with pytest.raises(ConfigError, match=words):
        RobustOptions(**{field: value})
    with pytest.raises(ConfigError, match=words):  # replace() checks too (how the optimize job sets the scale)
        replace(RobustOptions(), **{field: value})


def test_defaults_and_boundaries_are_accepted():
    opts = RobustOptions(accept_weight=0.0, gnc_max_outer=1, switch_prior=1e-6, gnc_c2=None)
    assert opts.accept_weight == 0.0 and opts.gnc_max_outer == 1
    assert RobustOptions().method == "gnc"


def test_optimize_with_a_zero_gnc_scale_is_an_error_naming_it(tmp_path, capsys):
    from posekit.cli.main import main

    graph = tmp_path / "g.g2o"
    graph.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\n"
                     "EDGE_SE2 0 1 1 0 0 100 0 0 100 0 1000\nEDGE_SE2 1 2 1 0 0 100 0 0 100 0 1000\n"
                     "EDGE_SE2 0 2 2 0 0 100 0 0 100 0 1000\n")
    rc = main(["optimize", str(graph), "--robust", "gnc", "--set", "robust_scale=0", "--no-plot",
               "-o", str(tmp_path / "r")])
    assert rc == 1
    assert "robust_scale must be a finite number > 0 (the kernel scale on chi2), got 0" in capsys.readouterr().err
