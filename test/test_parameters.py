"""One declaration per parameter: the configuration dataclasses' fields (default, sentence, unit,
range) are the source of the node's parameter specs, of docs/parameters.md and of the shipped
config/pls_planner.yaml."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from pls_planner.config import PlsConfig, load_config, read_parameters, walk_params
from pls_planner.replan import parameter_docs
from pls_planner.replan.settings import NODE_PARAMS, NodeSettings, all_specs, flatten, settings_from

ROOT = Path(__file__).resolve().parent.parent


def test_docs_parameters_md_is_generated_from_the_source():
    assert (ROOT / "docs" / "parameters.md").read_text() == parameter_docs.markdown() + "\n", \
        "docs/parameters.md is out of date: pls params markdown > docs/parameters.md"


def test_shipped_yaml_is_generated_from_the_source():
    assert (ROOT / "config" / "pls_planner.yaml").read_text() == parameter_docs.yaml_text(), \
        "config/pls_planner.yaml is out of date: pls params yaml > config/pls_planner.yaml"


def test_shipped_yaml_holds_every_default_of_the_source():
    flat = flatten(read_parameters())
    specs = {s.name: s for s in parameter_docs.shipped_specs()}
    assert set(flat) == set(specs)
    for name, spec in specs.items():
        assert flat[name] == spec.default and type(flat[name]) is type(spec.default), name
    assert load_config() == PlsConfig()
    assert settings_from(flat) == dataclasses.replace(NodeSettings())


def test_every_parameter_has_a_sentence_a_unit_where_it_has_one_and_a_range():
    specs = all_specs()
    assert len(specs) >= 90 and len({s.name for s in specs}) == len(specs)
    names = {s.name for s in specs}
    assert {"pls.t_d_s", "node.plan_budget_s", "node.other_arm.timeout_s"} <= names
    for s in specs:
        assert s.description[:1].isupper() and s.description.endswith("."), s.name
        assert "core configuration" not in s.description, s.name
        if s.kind in ("integer", "double", "double_array") and s.check is None:  # poses: checked by their own function
            assert s.low is not None and s.high is not None, s.name
            assert all(s.low <= x <= s.high for x in (s.default if isinstance(s.default, list) else [s.default])), s.name
        if s.name.endswith("_s"):
            assert s.unit == "s", s.name
        if s.name.endswith(("_m", "_rad")):
            assert s.unit == s.name.rsplit("_", 1)[-1], s.name
    for _name, f, _default in walk_params(PlsConfig):
        assert "doc" in f.metadata
    for f in dataclasses.fields(NodeSettings):
        assert "doc" in f.metadata
    assert len(NODE_PARAMS) == len(dataclasses.fields(NodeSettings))


def test_the_markdown_lists_every_parameter_once():
    md = parameter_docs.markdown()
    for s in all_specs():
        assert md.count(f"| `{s.name}` |") == 1, s.name
    assert yaml.safe_load(parameter_docs.yaml_text())["/**"]["ros__parameters"]["pls"]["t_d_s"] == 0.05


def test_the_lab_reference_and_its_files_are_generated_from_the_source():
    from pls_planner.lab import parameters

    assert (ROOT / "docs" / "lab-parameters.md").read_text() == parameters.markdown() + "\n", \
        "docs/lab-parameters.md is out of date: pls params markdown --file lab > docs/lab-parameters.md"
    for which in parameters.FILES:
        assert (ROOT / "config" / f"{which}.yaml").read_text() == parameters.yaml_text(which), \
            f"config/{which}.yaml is out of date: pls params yaml --file {which} > config/{which}.yaml"


def test_every_config_is_declared_with_param_and_its_file_holds_the_defaults():
    from pls_planner.lab.data.dataset import DatasetConfig, load_dataset_config
    from pls_planner.lab.data.proposal_dataset import ProposalDatasetConfig, proposal_config
    from pls_planner.learning.config import LearningConfig, load_learning_config

    for cls in (PlsConfig, NodeSettings, LearningConfig, DatasetConfig, ProposalDatasetConfig):
        for name, f, _default in walk_params(cls):
            doc = f.metadata.get("doc", "")
            assert doc[:1].isupper() and doc.endswith("."), (cls.__name__, name)
            if name.endswith("_s"):
                assert f.metadata["unit"] == "s", (cls.__name__, name)
    assert load_learning_config() == LearningConfig()
    assert load_dataset_config() == DatasetConfig()
    assert proposal_config({"shard_size": 3}) == dataclasses.replace(ProposalDatasetConfig(), shard_size=3)


def test_one_builder_refuses_what_does_not_fit_and_names_the_key():
    import pytest

    from pls_planner.errors import ConfigError
    from pls_planner.lab.data.proposal_dataset import proposal_config
    from pls_planner.learning.config import learning_config_from_mapping
    from pls_planner.params import build

    with pytest.raises(ConfigError, match=r"proposals\.runs: expected an integer"):
        proposal_config({"runs": 2.5})
    with pytest.raises(ConfigError, match=r"learning\.model\.fk_points\[0\]: expected 4 values"):
        learning_config_from_mapping({"model": {"fk_points": [["tool0", 0.0]]}})
    with pytest.raises(ConfigError, match=r"planning\.seed: expected an integer"):
        build(PlsConfig, {"planning": {"seed": "x"}}, "c")
    assert build(PlsConfig, {"planning": {"seed": 3.0}}, "c").planning.seed == 3
