"""config._validate: a process's first config is validated by a model of the sections it gives
(Config's other optional sections typed None), which must be indistinguishable from
Config.model_validate: the same Config, the same errors, the same dump. Each case runs in a fresh
interpreter, where Config's own validator is not built yet."""

from __future__ import annotations

import subprocess
import sys

from conftest import CONFIGS, PAPER_CONFIG

_PROBE_SAME = '''
import pickle, sys, tomllib
import levtune.config as c
from levtune.errors import ConfigError
paths = sys.argv[1:]
data = [tomllib.loads(open(p, encoding="utf-8").read()) for p in paths]
first = c.load_config(paths[0])
print("SECTIONS", c.Config.__pydantic_complete__, len(c._SECTIONS_MODELS))
dumped = c.dump(first, mode="json", exclude_defaults=True)
later = [c.load_config(p) for p in paths[1:]]  # other sections: Config's own validator
print("FULL", c.Config.__pydantic_complete__)
for path, config, d in zip(paths, [first, *later], data):
    same = c.Config.model_validate(d)
    assert type(config) is c.Config and config == same, path
    assert config.model_fields_set == same.model_fields_set, path
    assert pickle.loads(pickle.dumps(config)) == same, path
assert dumped == first.model_dump(mode="json", exclude_defaults=True)
print("SAME")
'''


def test_the_first_config_is_the_config_model_validate_gives():
    others = [CONFIGS / "ahmed2016-sensorless.toml", CONFIGS / "rickwaertz2021-tuned.toml"]
    result = subprocess.run([sys.executable, "-c", _PROBE_SAME, str(PAPER_CONFIG), *map(str, others)],
                            capture_output=True, text=True, timeout=120)
    assert "SECTIONS False 1\nFULL True\nSAME" in result.stdout, result.stdout + result.stderr[-2000:]


_PROBE_ERRORS = '''
import sys
import levtune.config as c
from levtune.errors import ConfigError
base = open(sys.argv[1], encoding="utf-8").read()
texts = [
    base.replace("kc = 3.5", 'kc = "x"'),
    base.replace("[drive]", "[drive]\\nfoo = 1"),
    base + "\\n[envelope]\\npayload = 3\\n",
    base + "\\n[sensors]\\nadc_bits = -3\\n",
    base + "\\ndob = 3\\n",
    base.replace("[gap_loop]", "[gap_loop]\\nsample_time = 0"),
    "[actuator]\\ngap = 1\\n",
]
unknown = [base.replace("[drive]", "[drivee]"), base + "\\n[envelop]\\npayload = [0, 1]\\n"]
def message(text):
    try:
        c.parse_config(text, file="a.toml")
    except ConfigError as exc:
        return str(exc)
    return "valid"
by_sections = []
for text in texts:
    c._SECTIONS_MODELS.clear()
    by_sections.append(message(text))
assert not c.Config.__pydantic_complete__
by_sections += [message(text) for text in unknown]  # Config's own validator, for its hints
c.Config.model_rebuild()
by_config = [message(text) for text in texts + unknown]
for a, b in zip(by_sections, by_config):
    assert a == b, (a, b)
print("ERRORS", len(by_config), sum(m != "valid" for m in by_config))
'''


def test_the_first_config_gets_the_errors_config_gives():
    result = subprocess.run([sys.executable, "-c", _PROBE_ERRORS, str(PAPER_CONFIG)], capture_output=True,
                            text=True, timeout=120)
    assert "ERRORS 9 9" in result.stdout, result.stdout + result.stderr[-2000:]
