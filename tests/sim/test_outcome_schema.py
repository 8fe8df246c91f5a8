"""The outcome schema is declared once; the Outcome class, stored arrays, file attributes and docs/api.md follow it."""

import dataclasses
import pathlib

import jax
import numpy as np

import rals_jax
from rals_jax.sim.outcome import CAUSES, OUTCOME_VARS, SCHEMA, Outcome, empty_outcomes, markdown_table, netcdf_attrs

#: The page whose ``outcome-table`` markers hold the table :func:`markdown_table` generates.
API_DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "api.md"


def test_api_doc_table_is_the_schemas():
    text = API_DOC.read_text(encoding="utf-8")
    start, end = text.index("<!-- outcome-table -->"), text.index("<!-- /outcome-table -->")
    assert text[start:end].split("\n", 1)[1].strip() == markdown_table().strip()


def test_the_table_has_one_home():
    """No other page carries a copy of the table, which no test would keep in step."""
    root = API_DOC.parents[1]
    pages = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    copies = [p.name for p in pages if p != API_DOC and "<!-- outcome-table -->" in p.read_text(encoding="utf-8")]
    assert copies == []


def test_outcome_class_and_arrays_follow_the_schema():
    assert tuple(f.name for f in dataclasses.fields(Outcome)) == OUTCOME_VARS == tuple(f.name for f in SCHEMA)
    empty = empty_outcomes(5, np.float32)
    assert tuple(empty) == OUTCOME_VARS
    for f in SCHEMA:
        a = empty[f.name]
        assert a.shape == (5,)
        assert a.dtype == (np.float32 if f.store == "float" else np.dtype(f.store)), f.name
        assert np.isnan(a).all() if f.kind == "float" else (a == f.fill).all()
    assert netcdf_attrs("cause")["flag_meanings"] == " ".join(CAUSES)
    assert netcdf_attrs("catch_time_s")["units"] == "s" and "units" not in netcdf_attrs("caught")


def test_simulate_and_grid_results_carry_the_schema():
    cfg = rals_jax.paper(chunk=128)
    la = rals_jax.sample_launches(jax.random.key(0), 16, cfg)
    out = rals_jax.simulate(jax.random.key(1), la, cfg, "oracle")
    kinds = {"bool": np.bool_, "int": np.integer, "float": np.floating}
    for f in SCHEMA:
        assert np.issubdtype(np.asarray(getattr(out, f.name)).dtype, kinds[f.kind]), f.name
    ds = rals_jax.evaluate_grid(rals_jax.Grid(axes={"method": ["oracle"]}, n_launches=16), cfg, 0, launches=la)
    for f in SCHEMA:
        assert ds[f.name].attrs == {k: v for k, v in netcdf_attrs(f.name).items() if k != "flag_values"} | (
            {"flag_values": ds[f.name].attrs["flag_values"]} if f.name == "cause" else {}
        )
