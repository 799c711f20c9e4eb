"""The closed-loop demo (README's first job before the benchmark existed)."""
import numpy as np

from experiments.demo import DEMO_SYSTEMS, print_table, run_demo, settling_time


def test_demo_oracle_beats_the_friction_blind_lhs_under_coulomb_friction(capsys):
    systems = [s for s in DEMO_SYSTEMS if "Coulomb" in s[0]]
    rows = {r.rhs: r for r in run_demo(systems=systems, progress=False)}
    assert rows["oracle"].final_error < 0.01 < rows["lhs"].final_error
    assert rows["oracle"].rms_e_pi < rows["lhs"].rms_e_pi
    assert np.isnan(rows["lhs"].settling_time) and rows["oracle"].settling_time > 0
    print_table(list(rows.values()))
    out = capsys.readouterr().out
    for r in rows.values():  # each row's computed final error is printed
        assert f"{r.final_error:.2e}" in out, (r.rhs, out)


def test_settling_time():
    errs = np.array([1.0, 0.5, 0.01, 0.2, 0.01, 0.0])
    assert settling_time(errs, 0.1, 0.05) == 0.4
    assert np.isnan(settling_time(np.array([1.0, 1.0]), 0.1, 0.05))
