"""A small fuzzylite-like fuzzy inference engine: terms, variables, rules, rule blocks, engine.

Owns the fuzzy arithmetic of the avoidance controller (chapter section 4): singleton
fuzzification, triangular / trapezoidal (open or closed) membership functions, rules written
as readable text, T-norm product, S-norm maximum, and Takagi-Sugeno singleton outputs
defuzzified by the weighted average of the aggregated term activations.

Rule grammar: the part of fuzzylite's that the rule base uses, and nothing else, so every
rule base this engine reads is also read, with the same meaning, by fuzzylite::

    rule       := "if" antecedent "then" consequent ("and" consequent)* ["with" weight]
    antecedent := conj ("or" conj)*
    conj       := unary ("and" unary)*
    unary      := "(" antecedent ")" | VAR "is" ["not"] TERM
    consequent := VAR "is" TERM

``and`` is the block's conjunction (T-norm), ``or`` its disjunction (S-norm) and the hedge
``VAR is not TERM`` is ``1 - membership``. fuzzylite has no prefix ``not (...)``; a rule
that needs one is written with De Morgan's laws (``not (a and b)`` becomes two rules, one
with ``a is not ...``, one with ``b is not ...``, whose maximum is the Zadeh complement).
"""

from __future__ import annotations

import math
import re
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

__all__ = [
    "FuzzyConfigError",
    "Term",
    "Triangle",
    "Trapezoid",
    "Constant",
    "InputVariable",
    "OutputVariable",
    "Rule",
    "RuleBlock",
    "Engine",
]

INF = math.inf


class FuzzyConfigError(ValueError):
    """An invalid term, variable, rule or engine definition (the message names the culprit)."""


def _check_params(kind: str, name: str, params: Sequence[float]) -> None:
    for p in params:
        if isinstance(p, float) and math.isnan(p):
            raise FuzzyConfigError(f"{kind} term '{name}' has a NaN parameter: {list(params)}")
    if any(params[i] > params[i + 1] for i in range(len(params) - 1)):
        raise FuzzyConfigError(
            f"{kind} term '{name}' needs non-decreasing vertices, got {list(params)} (a negative width is not a shape)"
        )


class Term:
    """A linguistic label with a membership function ``membership(x) -> [0, 1]``."""

    kind = "Term"
    name: str

    def membership(self, x: float) -> float:  # pragma: no cover - interface
        raise NotImplementedError

    def parameters(self) -> List[float]:  # pragma: no cover - interface
        raise NotImplementedError

    def breakpoints(self) -> List[float]:
        """Finite abscissae where the membership function changes slope (for coverage checks)."""
        return [p for p in self.parameters() if math.isfinite(p)]

    def __repr__(self) -> str:
        return f"{self.kind}({self.name!r}, {self.parameters()})"


class Triangle(Term):
    """Triangle with feet ``a``, ``c`` and peak ``b`` (a <= b <= c); 1 at b, 0 outside (a, c)."""

    kind = "Triangle"

    def __init__(self, name: str, a: float, b: float, c: float):
        self.name = name
        self.a, self.b, self.c = float(a), float(b), float(c)
        _check_params(self.kind, name, (self.a, self.b, self.c))
        if not all(math.isfinite(v) for v in (self.a, self.b, self.c)):
            raise FuzzyConfigError(f"Triangle term '{name}' needs finite vertices, got {self.parameters()}")
        if self.a == self.c:
            raise FuzzyConfigError(f"Triangle term '{name}' has zero width ({self.a} to {self.c})")

    def membership(self, x: float) -> float:
        if x <= self.a or x >= self.c:
            return 1.0 if x == self.b else 0.0
        if x < self.b:
            return (x - self.a) / (self.b - self.a)
        if x > self.b:
            return (self.c - x) / (self.c - self.b)
        return 1.0

    def parameters(self) -> List[float]:
        return [self.a, self.b, self.c]


class Trapezoid(Term):
    """Trapezoid ``a <= b <= c <= d``: rises on [a, b], 1 on [b, c], falls on [c, d].

    Open trapezoids (the chapter's "far" labels) use ``a = b = -inf`` or ``c = d = inf``.
    """

    kind = "Trapezoid"

    def __init__(self, name: str, a: float, b: float, c: float, d: float):
        self.name = name
        self.a, self.b, self.c, self.d = float(a), float(b), float(c), float(d)
        _check_params(self.kind, name, (self.a, self.b, self.c, self.d))
        if self.b == INF or self.c == -INF:
            raise FuzzyConfigError(f"Trapezoid term '{name}' has an empty plateau: {self.parameters()}")

    def membership(self, x: float) -> float:
        if x < self.b:
            if x <= self.a:
                return 0.0
            return (x - self.a) / (self.b - self.a)
        if x > self.c:
            if x >= self.d:
                return 0.0
            return (self.d - x) / (self.d - self.c)
        return 1.0

    def parameters(self) -> List[float]:
        return [self.a, self.b, self.c, self.d]


class Constant(Term):
    """Sugeno singleton output: the consequent contributes the value ``value``."""

    kind = "Constant"

    def __init__(self, name: str, value: float):
        self.name = name
        self.value = float(value)
        if not math.isfinite(self.value):
            raise FuzzyConfigError(f"Constant term '{name}' must be finite, got {value}")

    def membership(self, x: float) -> float:
        return self.value

    def parameters(self) -> List[float]:
        return [self.value]


TERM_KINDS = {"Triangle": (Triangle, 3), "Trapezoid": (Trapezoid, 4), "Constant": (Constant, 1)}

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_KEYWORDS = {"if", "then", "and", "or", "not", "is", "with"}


def _check_name(what: str, name: str) -> None:
    if not isinstance(name, str) or not _NAME.match(name) or name in _KEYWORDS:
        raise FuzzyConfigError(f"{what} name {name!r} must be an identifier and not a rule keyword")


class _Variable:
    def __init__(self, name: str, minimum: float, maximum: float, terms: Iterable[Term] = ()):
        _check_name("variable", name)
        self.name = name
        self.minimum, self.maximum = float(minimum), float(maximum)
        if not self.minimum < self.maximum:
            raise FuzzyConfigError(
                f"variable '{name}' range must have minimum < maximum, got [{self.minimum}, {self.maximum}]"
            )
        self.terms: List[Term] = []
        for t in terms:
            self.add_term(t)

    def add_term(self, term: Term) -> None:
        _check_name(f"term of variable '{self.name}'", term.name)
        if any(t.name == term.name for t in self.terms):
            raise FuzzyConfigError(f"variable '{self.name}' has two terms named '{term.name}'")
        self.terms.append(term)

    def term(self, name: str) -> Term:
        for t in self.terms:
            if t.name == name:
                return t
        raise FuzzyConfigError(
            f"variable '{self.name}' has no term '{name}' (terms: {', '.join(t.name for t in self.terms)})"
        )


class InputVariable(_Variable):
    """A crisp input fuzzified as a singleton; its terms must cover its whole range."""

    def validate(self) -> None:
        """Reject term sets that leave part of the range without any label (membership 0 everywhere).

        The membership functions are piecewise linear, so checking every breakpoint, the
        midpoints between consecutive breakpoints and one point beyond each end is exact.
        """
        if not self.terms:
            raise FuzzyConfigError(f"input variable '{self.name}' has no terms")
        for t in self.terms:
            if isinstance(t, Constant):
                raise FuzzyConfigError(
                    f"input variable '{self.name}' term '{t.name}' is a Constant; Constants are Sugeno outputs"
                )
        lo, hi = self.minimum, self.maximum
        pts = sorted({p for t in self.terms for p in t.breakpoints()} | {lo, hi})
        pts = [p for p in pts if math.isfinite(p)]
        probes = list(pts)
        probes += [(pts[i] + pts[i + 1]) / 2.0 for i in range(len(pts) - 1)]
        if pts:
            probes += [pts[0] - 1.0, pts[-1] + 1.0]
        for x in sorted(probes):
            if x < lo or x > hi:
                continue
            if max(t.membership(x) for t in self.terms) <= 0.0:
                raise FuzzyConfigError(
                    f"input variable '{self.name}': no term covers x = {x:g} (terms "
                    f"{[repr(t) for t in self.terms]}); neighbouring labels must overlap"
                )


class OutputVariable(_Variable):
    """A Sugeno output: Constant terms, aggregated by maximum, weighted-average defuzzified.

    ``default`` is returned when no rule fires (the output stays "no action").
    """

    def __init__(self, name: str, minimum: float, maximum: float, terms: Iterable[Term] = (), default: float = 0.0):
        super().__init__(name, minimum, maximum, terms)
        self.default = float(default)

    def validate(self) -> None:
        if not self.terms:
            raise FuzzyConfigError(f"output variable '{self.name}' has no terms")
        for t in self.terms:
            if not isinstance(t, Constant):
                raise FuzzyConfigError(
                    f"output variable '{self.name}' term '{t.name}' must be a Constant (Sugeno singleton), got {t.kind}"
                )
            if not self.minimum <= t.value <= self.maximum:
                raise FuzzyConfigError(
                    f"output variable '{self.name}' term '{t.name}' = {t.value} lies "
                    f"outside the range [{self.minimum}, {self.maximum}]"
                )


# --- rules ------------------------------------------------------------------------------------

_TOKEN = re.compile(r"\s*(\(|\)|[^\s()]+)")


def _tokenize(text: str) -> List[str]:
    pos, out = 0, []
    text = text.strip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:  # pragma: no cover - the pattern matches any non-space run
            raise FuzzyConfigError(f"cannot read rule text at {text[pos:]!r}")
        out.append(m.group(1))
        pos = m.end()
    return out


class Rule:
    """One rule, parsed from text against the engine's variables.

    The antecedent compiles to a nested tuple tree: ``("is", var_name, term, negated)``,
    ``("and", [nodes])``, ``("or", [nodes])``.
    """

    def __init__(self, text: str, inputs: Dict[str, InputVariable], outputs: Dict[str, OutputVariable]):
        self.text = " ".join(text.split())
        tokens = _tokenize(self.text)
        if not tokens or tokens[0] != "if":
            raise FuzzyConfigError(f"rule must start with 'if': {self.text!r}")
        if "then" not in tokens:
            raise FuzzyConfigError(f"rule has no 'then': {self.text!r}")
        split = tokens.index("then")
        self._inputs = inputs
        self._tokens, self._pos = tokens[1:split], 0
        if not self._tokens:
            raise FuzzyConfigError(f"rule has an empty antecedent: {self.text!r}")
        self.antecedent = self._parse_or()
        if self._pos != len(self._tokens):
            raise FuzzyConfigError(f"rule antecedent has unexpected {self._tokens[self._pos]!r}: {self.text!r}")
        rest = tokens[split + 1 :]
        self.weight = 1.0
        if "with" in rest:
            w = rest.index("with")
            if w != len(rest) - 2:
                raise FuzzyConfigError(f"'with' must be followed by one weight at the end: {self.text!r}")
            try:
                self.weight = float(rest[w + 1])
            except ValueError:
                raise FuzzyConfigError(f"rule weight {rest[w + 1]!r} is not a number: {self.text!r}") from None
            if not 0.0 <= self.weight <= 1.0:
                raise FuzzyConfigError(f"rule weight must be in [0, 1], got {self.weight}: {self.text!r}")
            rest = rest[:w]
        self.consequents: List[Tuple[OutputVariable, Constant]] = []
        i = 0
        while i < len(rest):
            if len(rest) - i < 3:
                raise FuzzyConfigError(f"consequent must read 'VAR is TERM': {self.text!r}")
            var, is_, term = rest[i : i + 3]
            if is_ != "is":
                raise FuzzyConfigError(f"consequent must read 'VAR is TERM', got {' '.join(rest[i : i + 3])!r}")
            if var not in outputs:
                raise FuzzyConfigError(f"rule uses unknown output variable '{var}': {self.text!r}")
            self.consequents.append((outputs[var], outputs[var].term(term)))
            i += 3
            if i < len(rest):
                if rest[i] != "and":
                    raise FuzzyConfigError(f"consequents are joined by 'and', got {rest[i]!r}: {self.text!r}")
                i += 1
                if i == len(rest):
                    raise FuzzyConfigError(f"dangling 'and' in consequent: {self.text!r}")
        if not self.consequents:
            raise FuzzyConfigError(f"rule has no consequent: {self.text!r}")
        del self._tokens, self._pos

    # recursive descent over self._tokens
    def _peek(self) -> Optional[str]:
        return self._tokens[self._pos] if self._pos < len(self._tokens) else None

    def _next(self) -> str:
        tok = self._peek()
        if tok is None:
            raise FuzzyConfigError(f"rule antecedent ends too early: {self.text!r}")
        self._pos += 1
        return tok

    def _parse_or(self):
        nodes = [self._parse_and()]
        while self._peek() == "or":
            self._next()
            nodes.append(self._parse_and())
        return nodes[0] if len(nodes) == 1 else ("or", nodes)

    def _parse_and(self):
        nodes = [self._parse_unary()]
        while self._peek() == "and":
            self._next()
            nodes.append(self._parse_unary())
        return nodes[0] if len(nodes) == 1 else ("and", nodes)

    def _parse_unary(self):
        tok = self._next()
        if tok == "not":
            raise FuzzyConfigError(
                f"prefix 'not' is not FLL (fuzzylite only has the hedge 'VAR is not TERM'; split "
                f"'not (a and b)' into rules by De Morgan's laws): {self.text!r}"
            )
        if tok == "(":
            node = self._parse_or()
            if self._next() != ")":
                raise FuzzyConfigError(f"missing ')' in rule: {self.text!r}")
            return node
        if tok not in self._inputs:
            raise FuzzyConfigError(f"rule uses unknown input variable '{tok}': {self.text!r}")
        if self._next() != "is":
            raise FuzzyConfigError(f"expected 'is' after '{tok}': {self.text!r}")
        negated = False
        term_name = self._next()
        if term_name == "not":
            negated, term_name = True, self._next()
        return ("is", tok, self._inputs[tok].term(term_name), negated)


def _evaluate(node, crisp: Dict[str, float], cache: Dict[Tuple[str, str], float], tnorm, snorm) -> float:
    kind = node[0]
    if kind == "is":
        key = (node[1], node[2].name)
        mu = cache.get(key)
        if mu is None:
            mu = node[2].membership(crisp[node[1]])
            cache[key] = mu
        return 1.0 - mu if node[3] else mu
    if kind == "and":
        acc = 1.0
        for child in node[1]:
            v = _evaluate(child, crisp, cache, tnorm, snorm)
            if v <= 0.0:
                return 0.0  # both T-norms used here are 0 as soon as one operand is 0
            acc = tnorm(acc, v)
        return acc
    if kind == "or":
        acc = 0.0
        for child in node[1]:
            acc = snorm(acc, _evaluate(child, crisp, cache, tnorm, snorm))
        return acc
    raise AssertionError(f"unknown rule node {kind!r}")  # pragma: no cover - the parser makes only these


TNORMS = {"AlgebraicProduct": lambda a, b: a * b, "Minimum": min}
SNORMS = {"Maximum": max, "AlgebraicSum": lambda a, b: a + b - a * b}


class RuleBlock:
    """A named list of rules sharing a conjunction (T-norm) and a disjunction (S-norm)."""

    def __init__(
        self, name: str, rules: Iterable[Rule] = (), conjunction: str = "AlgebraicProduct", disjunction: str = "Maximum"
    ):
        _check_name("rule block", name)
        if conjunction not in TNORMS:
            raise FuzzyConfigError(
                f"rule block '{name}': unknown conjunction {conjunction!r} (choose one of {sorted(TNORMS)})"
            )
        if disjunction not in SNORMS:
            raise FuzzyConfigError(
                f"rule block '{name}': unknown disjunction {disjunction!r} (choose one of {sorted(SNORMS)})"
            )
        self.name = name
        self.conjunction, self.disjunction = conjunction, disjunction
        self.rules: List[Rule] = list(rules)


class Engine:
    """Inputs, Sugeno outputs and rule blocks; :meth:`process` maps crisp inputs to crisp outputs.

    Aggregation per output term is the maximum of the firing strengths (times rule weights) of
    the rules concluding it; the crisp output is ``sum(a_k * z_k) / sum(a_k)`` over its terms,
    or the variable's ``default`` when nothing fires.
    """

    def __init__(self, name: str = "engine", description: str = ""):
        _check_name("engine", name)
        self.name = name
        self.description = description
        self.inputs: Dict[str, InputVariable] = {}
        self.outputs: Dict[str, OutputVariable] = {}
        self.blocks: List[RuleBlock] = []
        self._compiled = None

    def add_input(self, var: InputVariable) -> InputVariable:
        if var.name in self.inputs or var.name in self.outputs:
            raise FuzzyConfigError(f"engine already has a variable named '{var.name}'")
        self.inputs[var.name] = var
        self._compiled = None
        return var

    def add_output(self, var: OutputVariable) -> OutputVariable:
        if var.name in self.inputs or var.name in self.outputs:
            raise FuzzyConfigError(f"engine already has a variable named '{var.name}'")
        self.outputs[var.name] = var
        self._compiled = None
        return var

    def add_block(
        self, name: str, rules: Iterable[str] = (), conjunction: str = "AlgebraicProduct", disjunction: str = "Maximum"
    ) -> RuleBlock:
        block = RuleBlock(name, [], conjunction, disjunction)
        for text in rules:
            block.rules.append(Rule(text, self.inputs, self.outputs))
        self.blocks.append(block)
        self._compiled = None
        return block

    def rule(self, text: str) -> Rule:
        """Parse ``text`` against this engine's variables (raises FuzzyConfigError)."""
        return Rule(text, self.inputs, self.outputs)

    def validate(self) -> "Engine":
        """Check every variable (coverage, Sugeno outputs) and that at least one rule exists."""
        for v in self.inputs.values():
            v.validate()
        for v in self.outputs.values():
            v.validate()
        if not any(b.rules for b in self.blocks):
            raise FuzzyConfigError(f"engine '{self.name}' has no rules")
        return self

    def activations(self, crisp: Dict[str, float]) -> Dict[str, Dict[str, float]]:
        """Aggregated activation of every output term, ``{output: {term: activation}}``."""
        missing = [n for n in self.inputs if n not in crisp]
        if missing:
            raise FuzzyConfigError(f"engine '{self.name}' is missing input values for {missing}")
        acts: Dict[str, Dict[str, float]] = {name: {} for name in self.outputs}
        cache: Dict[Tuple[str, str], float] = {}
        for block in self.blocks:
            tnorm, snorm = TNORMS[block.conjunction], SNORMS[block.disjunction]
            for rule in block.rules:
                strength = _evaluate(rule.antecedent, crisp, cache, tnorm, snorm) * rule.weight
                if strength <= 0.0:
                    continue
                for var, term in rule.consequents:
                    slot = acts[var.name]
                    if strength > slot.get(term.name, 0.0):
                        slot[term.name] = strength
        return acts

    def process(self, crisp: Dict[str, float]) -> Dict[str, float]:
        """Crisp outputs ``{output: value}`` for crisp inputs ``{input: value}``."""
        acts = self.activations(crisp)
        out = {}
        for name, var in self.outputs.items():
            num = den = 0.0
            for term_name, a in acts[name].items():
                num += a * var.term(term_name).value
                den += a
            out[name] = num / den if den > 0.0 else var.default
        return out

    # -- the fast path used by the planner -----------------------------------------------------
    def compile(self, peaks: Optional[Sequence[str]] = None):
        """A function ``f(values) -> (outputs, peaks)`` for the planner's inner loop.

        ``values`` is a sequence of exactly one value per input, in the order of
        :attr:`input_names`; the result lists the crisp
        outputs and the largest aggregated term activation per output, in
        :attr:`output_names` order. Same arithmetic as :meth:`process`: the rule base is
        translated once into straight-line Python (memberships inlined, no tree walking); a rule
        that is a pure conjunction is only evaluated when its first plain membership is > 0
        (sparse: most rules are zero for any input; consecutive rules with the same first
        membership share one test), which leaves every output bit-identical.

        Parameters
        ----------
        peaks : sequence of str, optional
            Output names whose peak activation is wanted; the peaks list then holds only those,
            in this order (the planner reads the rotation outputs' peaks only). Default: all.
        """
        if peaks is not None:
            wanted = tuple(peaks)
            unknown = [n for n in wanted if n not in self.outputs]
            if unknown:
                raise FuzzyConfigError(
                    f"compile(peaks=...) names unknown outputs {unknown}; the engine has {list(self.outputs)}"
                )
            base = self.compile()
            variants = base.__dict__.setdefault("variants", {})  # dropped with the base on any edit
            run = variants.get(wanted)
            if run is None:
                run = variants[wanted] = self._compile_for(wanted)
            return run
        if self._compiled is not None:
            return self._compiled
        self._compiled = self._compile_for(None)
        return self._compiled

    def _compile_for(self, wanted):
        in_names = list(self.inputs)
        out_names = list(self.outputs)
        if any(b.conjunction != "AlgebraicProduct" or b.disjunction != "Maximum" for b in self.blocks):
            return self._generic_compiled(in_names, out_names, wanted)
        in_index = {n: i for i, n in enumerate(in_names)}
        lines = ["def _run(values):"]
        mu_of: Dict[Tuple[str, str], str] = {}

        def num(v: float) -> str:
            return repr(float(v))

        def membership_code(term: Term, x: str) -> str:
            if isinstance(term, Triangle):
                a, b, c = term.a, term.b, term.c
                rise = f"({x} - {num(a)}) / {num(b - a)}" if b > a else "1.0"
                fall = f"({num(c)} - {x}) / {num(c - b)}" if c > b else "1.0"
                return (
                    f"(1.0 if {x} == {num(b)} else 0.0) if ({x} <= {num(a)} or {x} >= {num(c)}) else "
                    f"(({rise}) if {x} < {num(b)} else (({fall}) if {x} > {num(b)} else 1.0))"
                )
            a, b, c, d = term.a, term.b, term.c, term.d
            if b == -INF:
                left = "1.0"
            else:
                left = f"(0.0 if {x} <= {num(a)} else ({x} - {num(a)}) / {num(b - a)})" if b > a else "0.0"
            if c == INF:
                right = "1.0"
            else:
                right = f"(0.0 if {x} >= {num(d)} else ({num(d)} - {x}) / {num(d - c)})" if d > c else "0.0"
            left_test = "False" if b == -INF else f"{x} < {num(b)}"
            right_test = "False" if c == INF else f"{x} > {num(c)}"
            return f"({left} if {left_test} else ({right} if {right_test} else 1.0))"

        def mu(var: str, term: Term) -> str:
            key = (var, term.name)
            if key not in mu_of:
                name = f"m{len(mu_of)}"
                mu_of[key] = name
                lines.append(f"    {name} = {membership_code(term, f'x{in_index[var]}')}")
            return mu_of[key]

        shared: Dict[str, str] = {}

        def named(code: str) -> str:
            # common subexpressions (the same zone appears in several rules) are computed once
            if code not in shared:
                shared[code] = f"e{len(shared)}"
                lines.append(f"    {shared[code]} = {code}")
            return shared[code]

        def emit_max(target: str, parts: List[str]) -> None:
            # the builtin max() written out (same comparisons in the same order, so the same
            # result): a call per rule and output costs more than the membership arithmetic
            lines.append(f"    {target} = {parts[0]}")
            for part in parts[1:]:
                lines.append(f"    if {part} > {target}: {target} = {part}")

        def expr(node) -> str:
            kind = node[0]
            if kind == "is":
                m = mu(node[1], node[2])
                return named(f"1.0 - {m}") if node[3] else m
            parts = [expr(c) for c in node[1]]
            if kind == "and":
                return named(" * ".join(parts))
            key = "max(" + ", ".join(parts) + ")"
            if key not in shared:
                shared[key] = f"e{len(shared)}"
                emit_max(shared[key], parts)
            return shared[key]

        if in_names:  # one unpacking instead of an index per input
            lines.append("    " + "".join(f"x{i}, " for i in range(len(in_names))) + "= values")

        def factors(node):
            # the memberships of a pure conjunction ("is" nodes joined by "and"), else None
            nodes = [node] if node[0] == "is" else (node[1] if node[0] == "and" else None)
            if nodes is None or any(n[0] != "is" for n in nodes):
                return None
            return [(mu(n[1], n[2]), n[3]) for n in nodes]

        # Sparse evaluation: most rules have a zero membership for the current inputs. A rule
        # that is a pure conjunction is evaluated only when its first plain (not negated)
        # membership is > 0, and its activation then raises the slots it concludes. Slots
        # start at 0.0: memberships are +0.0 or positive, so skipping zero activations leaves
        # every maximum, and with it every output, exactly as the dense evaluation (and
        # Engine.process, which skips them too) computes it.
        rules = []
        for block in self.blocks:
            for rule in block.rules:
                facs = factors(rule.antecedent)
                code = expr(rule.antecedent) if facs is None else None  # other shapes: computed densely
                keys = [(out_names.index(var.name), self._term_index(var, term)) for var, term in rule.consequents]
                rules.append((rule, facs, code, keys))
        slot_names = {}
        for _, _, _, keys in rules:
            for key in keys:
                if key not in slot_names:
                    slot_names[key] = f"a{key[0]}_{key[1]}"
                    lines.append(f"    {slot_names[key]} = 0.0")
        guard = None  # the membership the open 'if' block tests: consecutive rules share it
        for r, (rule, facs, code, keys) in enumerate(rules):
            indent = "    "
            this_guard = None
            if facs is not None:
                parts = [f"(1.0 - {m})" if negated else m for m, negated in facs]
                plain = [m for m, negated in facs if not negated]
                if plain:
                    this_guard = plain[0]
                    if this_guard != guard:
                        lines.append(f"    if {this_guard} > 0.0:")
                    indent = "        "
                code = f"r{r}"
                lines.append(f"{indent}{code} = {' * '.join(parts)}")
            guard = this_guard
            if rule.weight != 1.0:
                lines.append(f"{indent}r{r} = {code} * {num(rule.weight)}")
                code = f"r{r}"
            for key in keys:
                a = slot_names[key]
                lines.append(f"{indent}if {code} > {a}: {a} = {code}")

        def product(a: str, v: float) -> str:
            # a slot is finite and >= +0.0, so a * +0.0 is exactly +0.0: the literal saves the multiply
            return "0.0" if v == 0.0 and math.copysign(1.0, v) > 0.0 else f"{a} * {num(v)}"

        outs, peak_of = [], {}
        for o, name in enumerate(out_names):
            var = self.outputs[name]
            acts = []
            for k, term in enumerate(var.terms):
                if (o, k) not in slot_names:
                    continue
                acts.append((slot_names[(o, k)], term.value))
            if not acts:
                outs.append(num(var.default))
                peak_of[name] = "0.0"
                continue
            den = " + ".join(a for a, _ in acts)
            numer = " + ".join(product(a, v) for a, v in acts)
            lines.append(f"    d{o} = {den}")
            lines.append(f"    o{o} = ({numer}) / d{o} if d{o} > 0.0 else {num(var.default)}")
            outs.append(f"o{o}")
            if wanted is None or name in wanted:
                emit_max(f"p{o}", [a for a, _ in acts])
                peak_of[name] = f"p{o}"
        peaks = [peak_of[n] for n in (out_names if wanted is None else wanted)]
        lines.append(f"    return [{', '.join(outs)}], [{', '.join(peaks)}]")
        namespace: Dict[str, object] = {}
        exec(
            compile("\n".join(lines), f"<fuzzy engine {self.name}>", "exec"), namespace
        )  # generated from validated numbers and names only
        if wanted is None:
            self._source = "\n".join(lines)
        return namespace["_run"]

    def _generic_compiled(self, in_names, out_names, wanted=None):
        names = out_names if wanted is None else list(wanted)

        def run(values):
            crisp = dict(zip(in_names, values))
            acts = self.activations(crisp)
            res = self.process(crisp)
            return [res[n] for n in out_names], [max(acts[n].values(), default=0.0) for n in names]

        return run

    @staticmethod
    def _term_index(var: OutputVariable, term: Term) -> int:
        return [t.name for t in var.terms].index(term.name)

    @property
    def input_names(self) -> List[str]:
        return list(self.inputs)

    @property
    def output_names(self) -> List[str]:
        return list(self.outputs)
