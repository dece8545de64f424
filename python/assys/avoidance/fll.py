"""Reader and writer of the fuzzylite language (FLL) for :class:`~assys.avoidance.fuzzy.Engine`.

Owns the text form of the rule base, so the controller is data a user can read, edit and load.
The subset understood is what the engine models: ``Engine``, ``InputVariable`` and
``OutputVariable`` sections with ``range``, ``term`` (Triangle, Trapezoid, Constant) and
``default``, and ``RuleBlock`` sections with ``conjunction``, ``disjunction`` and ``rule``.
Keys fuzzylite writes that have no effect here (``enabled``, ``lock-range``, ``aggregation``,
``defuzzifier``, ``implication``, ``activation``, ``lock-previous``) are accepted when they hold
the values the engine implements, and rejected otherwise, so a file never silently means
something else. ``#`` starts a comment.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import List, Union

from .fuzzy import TERM_KINDS, Engine, FuzzyConfigError, InputVariable, OutputVariable

__all__ = ["read_fll", "load_fll", "write_fll", "save_fll"]

_FIXED_KEYS = {
    "enabled": {"true"},
    "lock-range": {"false"},
    "lock-previous": {"false"},
    "aggregation": {"Maximum"},
    "defuzzifier": {"WeightedAverage", "WeightedAverage TakagiSugeno", "WeightedAverage Automatic"},
    "implication": {"AlgebraicProduct", "Minimum", "none"},
    "activation": {"General"},
}


def _number(text: str, where: str) -> float:
    t = text.strip().lower()
    if t in ("inf", "+inf"):
        return math.inf
    if t == "-inf":
        return -math.inf
    try:
        value = float(t)
    except ValueError:
        raise FuzzyConfigError(f"{where}: {text!r} is not a number") from None
    if math.isnan(value):
        raise FuzzyConfigError(f"{where}: NaN is not allowed")
    return value


def _fmt(x: float) -> str:
    if x == math.inf:
        return "inf"
    if x == -math.inf:
        return "-inf"
    return repr(float(x)).rstrip("0").rstrip(".") if "e" not in repr(float(x)) else repr(float(x))


def read_fll(text: str) -> Engine:
    """Parse FLL text into a validated :class:`Engine`.

    Raises
    ------
    FuzzyConfigError
        With the line number and the offending text for anything malformed.
    """
    engine = None
    section = None  # ("input"|"output"|"block", object, pending rule texts)
    pending_blocks = []  # (block kwargs, [(lineno, rule text)])
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if ":" not in line:
            raise FuzzyConfigError(f"FLL line {lineno}: expected 'key: value', got {raw.strip()!r}")
        key, value = (s.strip() for s in line.split(":", 1))
        where = f"FLL line {lineno}"
        if key == "Engine":
            if engine is not None:
                raise FuzzyConfigError(f"{where}: a file holds one Engine")
            engine = Engine(value or "engine")
            section = ("engine", engine)
            continue
        if engine is None:
            raise FuzzyConfigError(f"{where}: the file must start with 'Engine: <name>'")
        if key == "InputVariable":
            var = InputVariable(value, -math.inf, math.inf)
            engine.add_input(var)
            section = ("input", var)
        elif key == "OutputVariable":
            var = OutputVariable(value, -math.inf, math.inf)
            engine.add_output(var)
            section = ("output", var)
        elif key == "RuleBlock":
            block = {"name": value or "rules", "conjunction": "AlgebraicProduct", "disjunction": "Maximum"}
            pending_blocks.append((block, []))
            section = ("block", block)
        elif key == "description":
            if section and section[0] == "engine":
                engine.description = value
        elif key in _FIXED_KEYS:
            if value not in _FIXED_KEYS[key]:
                raise FuzzyConfigError(
                    f"{where}: '{key}: {value}' is not supported (this engine implements {sorted(_FIXED_KEYS[key])})"
                )
        elif key == "range":
            if not section or section[0] not in ("input", "output"):
                raise FuzzyConfigError(f"{where}: 'range' outside a variable")
            parts = value.split()
            if len(parts) != 2:
                raise FuzzyConfigError(f"{where}: range needs two numbers, got {value!r}")
            lo, hi = _number(parts[0], where), _number(parts[1], where)
            if not lo < hi:
                raise FuzzyConfigError(f"{where}: range minimum must be below maximum, got {lo} {hi}")
            section[1].minimum, section[1].maximum = lo, hi
        elif key == "default":
            if not section or section[0] != "output":
                raise FuzzyConfigError(f"{where}: 'default' outside an OutputVariable")
            d = value.strip().lower()
            if d == "nan":
                raise FuzzyConfigError(f"{where}: default must be a number (NaN would hide a no-rule state)")
            section[1].default = _number(value, where)
        elif key == "term":
            if not section or section[0] not in ("input", "output"):
                raise FuzzyConfigError(f"{where}: 'term' outside a variable")
            parts = value.split()
            if len(parts) < 2 or parts[1] not in TERM_KINDS:
                raise FuzzyConfigError(
                    f"{where}: term must read 'name Kind params...', Kind one of {sorted(TERM_KINDS)}, got {value!r}"
                )
            cls, n_params = TERM_KINDS[parts[1]]
            params = [_number(p, where) for p in parts[2:]]
            if len(params) != n_params:
                raise FuzzyConfigError(f"{where}: {parts[1]} takes {n_params} parameters, got {len(params)}")
            try:
                section[1].add_term(cls(parts[0], *params))
            except FuzzyConfigError as exc:
                raise FuzzyConfigError(f"{where}: {exc}") from None
        elif key in ("conjunction", "disjunction"):
            if not section or section[0] != "block":
                raise FuzzyConfigError(f"{where}: '{key}' outside a RuleBlock")
            section[1][key] = value
        elif key == "rule":
            if not section or section[0] != "block":
                raise FuzzyConfigError(f"{where}: 'rule' outside a RuleBlock")
            pending_blocks[-1][1].append((lineno, value))
        else:
            raise FuzzyConfigError(f"{where}: unknown key {key!r}")
    if engine is None:
        raise FuzzyConfigError("FLL text holds no 'Engine:' section")
    for block, rules in pending_blocks:
        b = engine.add_block(block["name"], [], block["conjunction"], block["disjunction"])
        for lineno, text_ in rules:
            try:
                b.rules.append(engine.rule(text_))
            except FuzzyConfigError as exc:
                raise FuzzyConfigError(f"FLL line {lineno}: {exc}") from None
    return engine.validate()


def load_fll(path: Union[str, Path]) -> Engine:
    """Read an FLL file (see :func:`read_fll`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise FuzzyConfigError(f"cannot read rule base {p}: {exc}") from None
    try:
        return read_fll(text)
    except FuzzyConfigError as exc:
        raise FuzzyConfigError(f"{p}: {exc}") from None


def write_fll(engine: Engine) -> str:
    """The engine as FLL text; ``read_fll(write_fll(e))`` rebuilds the same terms and rules."""
    out: List[str] = [f"Engine: {engine.name}"]
    if engine.description:
        out.append(f"  description: {engine.description}")
    for var in engine.inputs.values():
        out += [
            f"InputVariable: {var.name}",
            "  enabled: true",
            f"  range: {_fmt(var.minimum)} {_fmt(var.maximum)}",
            "  lock-range: false",
        ]
        out += [f"  term: {t.name} {t.kind} {' '.join(_fmt(p) for p in t.parameters())}" for t in var.terms]
    for var in engine.outputs.values():
        out += [
            f"OutputVariable: {var.name}",
            "  enabled: true",
            f"  range: {_fmt(var.minimum)} {_fmt(var.maximum)}",
            "  lock-range: false",
            "  aggregation: Maximum",
            "  defuzzifier: WeightedAverage TakagiSugeno",
            f"  default: {_fmt(var.default)}",
            "  lock-previous: false",
        ]
        out += [f"  term: {t.name} {t.kind} {_fmt(t.value)}" for t in var.terms]
    for block in engine.blocks:
        out += [
            f"RuleBlock: {block.name}",
            "  enabled: true",
            f"  conjunction: {block.conjunction}",
            f"  disjunction: {block.disjunction}",
            "  implication: AlgebraicProduct",
            "  activation: General",
        ]
        out += [f"  rule: {r.text}" for r in block.rules]
    return "\n".join(out) + "\n"


def save_fll(engine: Engine, path: Union[str, Path]) -> Path:
    """Write :func:`write_fll` text to ``path``; returns the path."""
    p = Path(path)
    p.write_text(write_fll(engine), encoding="utf-8")
    return p
