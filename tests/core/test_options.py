"""Every env option is declared once (flexmas_env/core/options.py); what is derived from the
declarations equals them, and the generated texts in the files are up to date."""

import ast
import inspect
from dataclasses import fields
from pathlib import Path

import pytest

from flexmas_env.core.env_config import EnvConfig, make_config
from flexmas_env.core.options import OPTION, OPTIONS, EnvOptions
from flexmas_env.core.plain_data import ENV_OPTIONS
from tools import options_docs

ROOT = Path(__file__).resolve().parents[2]


def test_each_option_is_declared_once():
    names = [f.name for f in fields(EnvOptions)]
    assert len(names) == len(set(names)) == len(OPTIONS)
    assert [o.name for o in OPTIONS] == names


def test_the_derived_lists_are_the_declarations():
    names = tuple(o.name for o in OPTIONS)
    assert ENV_OPTIONS == names
    assert tuple(inspect.signature(make_config).parameters) == names
    assert [f.name for f in fields(EnvConfig)] == [o.name for o in OPTIONS if o.stored]
    defaults = {k: p.default for k, p in inspect.signature(make_config).parameters.items()}
    assert defaults == {o.name: o.default for o in OPTIONS}


def test_no_module_repeats_the_option_list():
    """No tuple literal of three or more option names outside the declarations."""
    names = set(ENV_OPTIONS)
    for path in [*ROOT.glob("flexmas_env/*.py"), *ROOT.glob("baselines/*.py"),
                 *ROOT.glob("training/*.py")]:  # fmt: skip
        if path.name == "options.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Tuple, ast.List)):
                strs = [e.value for e in node.elts if isinstance(e, ast.Constant)]
                hits = [s for s in strs if isinstance(s, str) and s in names]
                assert len(hits) < 6, f"{path.name}:{node.lineno} lists options {hits}"


@pytest.mark.parametrize("opt", OPTIONS, ids=[o.name for o in OPTIONS])
def test_the_default_passes_the_check(opt):
    make_config(**{opt.name: opt.default})


def test_bounds_are_checked_by_the_declaration():
    for name in ("n_segments", "frame_skip"):
        opt = OPTION[name]
        with pytest.raises(ValueError, match=rf"{name} must be an integer in \["):
            make_config(**{name: int(opt.high) + 1})
    match = r"param_spread must be a finite number in \[0, 100\) \[%\]"
    with pytest.raises(ValueError, match=match):
        make_config(param_spread=100.0)
    with pytest.raises(TypeError, match="unexpected keyword argument 'speed'"):
        make_config(speed=1)


def test_the_docstring_block_is_the_generated_text():
    text = options_docs.DOCSTRING_FILE.read_text()
    assert options_docs.docstring_in_file(text) == options_docs.docstring_block(), (
        "regenerate it: python -m tools.options_docs --write"
    )
    assert all(len(line) <= 100 for line in options_docs.docstring_block().splitlines())


def test_the_option_table_of_the_environment_page_is_the_generated_text():
    text = options_docs.ENVIRONMENT_PAGE.read_text()
    assert options_docs.table_in_file(text) == options_docs.options_table(), (
        "regenerate it: python -m tools.options_docs --write"
    )


def test_the_environment_page_holds_the_envs_docstring():
    text = options_docs.ENVIRONMENT_PAGE.read_text()
    assert options_docs.reference_in_file(text) == options_docs.environment_reference(), (
        "regenerate it: python -m tools.options_docs --write"
    )


def test_the_docstring_becomes_markdown():
    doc = (
        "Title line.\n\n## Rewards\n\nSee :class:`~a.b.C` and :mod:`a.b`; ``x = 1``::\n\n"
        "    r = x\n\n```python\nprint(``y``)  # :func:`f`\n```\n"
    )
    assert options_docs.markdown_from_docstring(doc) == (
        "Title line.\n\n### Rewards\n\nSee `C` and `a.b`; `x = 1`:\n\n"
        "    r = x\n\n```python\nprint(``y``)  # :func:`f`\n```"
    )


def test_the_command_line_flags_come_from_the_declarations():
    from baselines.eval_args import SCENARIO_DESTS, build_parser

    parser = build_parser()
    flags = {a.dest: a for a in parser._actions}
    for name in SCENARIO_DESTS:
        assert flags[name].help.replace("%%", "%").startswith(OPTION[name].help)
    assert set(SCENARIO_DESTS) == {o.name for o in OPTIONS if o.cli}
