import importlib

import pytest

from monospheres_daemon import cli


@pytest.mark.parametrize(("words", "module_name"), [(w, m) for w, m, _ in cli.COMMANDS], ids=lambda x: str(x))
def test_every_registered_command_has_a_module_with_the_protocol(words, module_name):
    module = importlib.import_module(module_name)
    assert callable(module.add_arguments) and callable(module.run)
    parser = cli.build_parser([*words, "--help"])
    assert parser.prog == "monospheres"


def test_unknown_command_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["no-such-command"])
    assert e.value.code == 2
    assert "invalid choice" in capsys.readouterr().err
