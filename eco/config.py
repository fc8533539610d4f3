"""Configuration schema helpers: frozen dataclasses are the schema, YAML only overrides them.

Every config in eco is a frozen dataclass whose fields carry a docstring (a string literal right
after the field). ``from_dict`` builds one from a nested mapping and refuses unknown keys and
wrong value types with a message that names the key, the valid keys and the expected type, so
that a typo in a YAML file fails before any work is done.

What a field's value may be is declared on the field, and one walk, ``check_fields``, checks
it. ``x: float = checked(1.0, POSITIVE)`` is an input rule: every config read from a file or
overrides (``from_dict``) and every run config that is finalized must pass it, along with
"every float is finite"; code may build a config outside it on purpose (a fault injection's
negative damping, a frozen learner's zero learning rate). ``x: int = invariant(1, AT_LEAST_1)``
is a rule without which the config cannot be used (a layer of width 0): every config family
calls ``check_fields(self, construction=True)`` from its ``__post_init__``, so no instance
breaks it. A broken rule is a ``FieldError``, a ``ConfigError`` whose one line is
``KEY = VALUE ALLOWED`` (``ppo.actor_lr = 0.0 must be positive``). ``ConfigError`` is the only
exception a config check raises.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import types
import typing
from pathlib import Path
from typing import Any, Callable, Mapping, TypeVar

T = TypeVar("T")


#: A device: ``cpu``, ``cuda`` or ``cuda:N`` (N a GPU index).
DEVICE_PATTERN = re.compile(r"^(cpu|cuda(:[0-9]+)?)$")


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message says which and how to fix it."""


# ---- field rules: what a config field's value may be, declared on the field -----------------------

#: The metadata keys under which ``checked`` / ``invariant`` store a field's rules and their kind.
RULES = "eco.rules"
INVARIANT = "eco.invariant"


@dataclasses.dataclass(frozen=True)
class Rule:
    """What one config field allows. ``test(value)`` must be true; ``allowed`` completes the
    message ``KEY = VALUE ALLOWED`` (e.g. ``must be positive``). A None value (an optional field
    left unset) is never tested.

    ``relation``: the bound involves other fields of the same config: ``test(value, config)``,
    and ``allowed`` is a template formatted with ``c`` (the config) and ``at`` (its key prefix,
    ``"train."``: write ``{at}batch_size`` to name a sibling), or a callable ``allowed(c, at)``.
    ``each``: the test applies to every entry of a tuple and the message names ``KEY[i]``."""

    test: Callable[..., bool]
    allowed: str | Callable[[Any, str], str]
    relation: bool = False
    each: bool = False

    def passes(self, value: Any, config: Any) -> bool:
        """Whether ``value`` passes; a test that cannot compare the value (a string where a number
        belongs, in a config built in code) fails instead of raising."""
        try:
            return bool(self.test(value, config) if self.relation else self.test(value))
        except (TypeError, ValueError, AttributeError, ArithmeticError):
            return False

    def text(self, config: Any, at: str) -> str:
        """What the value must be, with the config's numbers filled in."""
        if callable(self.allowed):
            return self.allowed(config, at)
        return self.allowed.format(c=config, at=at) if self.relation else self.allowed


def rule(test: Callable[[Any], bool], allowed: str) -> Rule:
    """A bound on a value alone: ``rule(lambda v: v % 2 == 0, "must be even")``."""
    return Rule(test, allowed)


def relation(test: Callable[[Any, Any], bool], allowed: str | Callable[[Any, str], str]) -> Rule:
    """A bound that reads other fields of the config: ``test(value, config)``; see ``Rule``."""
    return Rule(test, allowed, relation=True)


def each(bound: Rule) -> Rule:
    """``bound`` applied to every entry of a tuple-valued field."""
    return dataclasses.replace(bound, each=True)


def at_least(low: float, note: str = "") -> Rule:
    """``value >= low`` (``note``: why, appended to the message)."""
    return Rule(lambda v: v >= low, f"must be at least {low}{note}")


def between(low: float, high: float, *, open_low: bool = False, open_high: bool = False, note: str = "") -> Rule:
    """``low <= value <= high``, either end open on request: ``[0, 1]``, ``(0, 1]``, ``(0, 1)``."""
    def test(v: Any) -> bool:
        return (v > low if open_low else v >= low) and (v < high if open_high else v <= high)

    shown = f"{'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"
    return Rule(test, f"must be in {shown}{note}")


def one_of(choices: tuple[Any, ...] | Callable[[], Any]) -> Rule:
    """``value in choices``; ``choices`` may be a callable giving them (a registry read when checked)."""
    def names() -> list[Any]:
        return list(choices() if callable(choices) else choices)

    return Rule(lambda v: v in names(), lambda c, at: f"is not one of {', '.join(map(str, names()))}")


POSITIVE = rule(lambda v: v > 0, "must be positive")
NON_NEGATIVE = rule(lambda v: v >= 0, "must be zero or positive")
AT_LEAST_1 = at_least(1)
AT_LEAST_2 = at_least(2)
FRACTION = between(0, 1)
#: Every float of every config (checked by ``check_fields`` without being declared).
FINITE = rule(math.isfinite, "is not a finite number; give a finite value")
#: ``cpu``, ``cuda`` or ``cuda:N``.
DEVICE = rule(lambda v: DEVICE_PATTERN.match(v) is not None, "is not cpu, cuda or cuda:N (N a GPU index, e.g. cuda:0)")


def checked(default: Any, *rules: Rule) -> Any:
    """A dataclass field with ``default`` whose value, read from input, must pass ``rules`` (kept in
    the field's metadata for ``check_fields``): ``actor_lr: float = checked(6e-5, POSITIVE)``."""
    return dataclasses.field(default=default, metadata={RULES: rules, INVARIANT: False})


def invariant(default: Any, *rules: Rule) -> Any:
    """A dataclass field with ``default`` whose value must pass ``rules`` in every instance, built
    in code or read from input (``check_fields(..., construction=True)``)."""
    return dataclasses.field(default=default, metadata={RULES: rules, INVARIANT: True})


def shown(value: Any) -> str:
    """A value as the user wrote it in YAML: ``true``, ``null``, ``[32, 0]``, ``'cpu:abc'``, ``-1.0``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(shown(v) for v in value) + "]"
    return repr(value)


class FieldError(ConfigError):
    """A config field's value breaks a rule declared on it (``check_fields``); the message is
    ``KEY = VALUE ALLOWED``, the key under the prefix ``at`` (``under`` moves it)."""

    def __init__(self, config: Any, name: str, value: Any, bound: Rule, at: str = "", index: int | None = None):
        self.config, self.name, self.value, self.bound, self.index = config, name, value, bound, index
        self.key = f"{at}{name}" + (f"[{index}]" if index is not None else "")
        super().__init__(f"{self.key} = {shown(value)} {bound.text(config, at)}")

    def under(self, where: str) -> "FieldError":
        """The same error with its key under ``where`` (``"ppo"``: ``ppo.actor_lr``)."""
        at = f"{where}." if where else getattr(type(self.config), "key_prefix", "")
        return FieldError(self.config, self.name, self.value, self.bound, at, self.index)

    def __reduce__(self):  # the rule holds lambdas: a pickled copy (a worker's refusal) is its line
        return ConfigError, (str(self),)


def check_fields(config: Any, *, construction: bool = False) -> None:
    """Refuse a field of the dataclass ``config`` that breaks a rule declared on it: a ``FieldError``.

    ``construction`` (a config family's ``__post_init__``): only the fields with invariants
    (``invariant``); otherwise (``from_dict``, ``check_config``) every field. A float value (or a
    float entry of a tuple) of a checked field must be finite, whatever its rules; then the fields'
    own bounds are checked, in declaration order,
    then the relations between fields (which may then rely on each field being in range). Nested
    configs are not entered (``check_config`` does). Keys are named under the class's
    ``key_prefix`` (a ClassVar, e.g. ``"model."``; default none); ``from_dict`` names them under
    the key path it builds the config at."""
    at = getattr(type(config), "key_prefix", "")
    fields = [f for f in dataclasses.fields(config) if not construction or f.metadata.get(INVARIANT)]
    for field in fields:
        value = getattr(config, field.name)
        values = list(enumerate(value)) if isinstance(value, tuple) else [(None, value)]
        for index, item in values:
            if isinstance(item, float) and not math.isfinite(item):
                raise FieldError(config, field.name, item, FINITE, at, index)
    for relations in (False, True):
        for field in fields:
            value = getattr(config, field.name)
            if value is None:
                continue
            for bound in field.metadata.get(RULES, ()):
                if bound.relation != relations:
                    continue
                if not bound.each:
                    if not bound.passes(value, config):
                        raise FieldError(config, field.name, value, bound, at)
                    continue
                if not isinstance(value, (tuple, list)):
                    raise FieldError(config, field.name, value, bound, at)
                for index, item in enumerate(value):
                    if not bound.passes(item, config):
                        raise FieldError(config, field.name, item, bound, at, index)


def check_config(config: Any, where: str = "") -> None:
    """``check_fields`` on ``config`` and on every config nested in it, each key named by its path
    (``sim.dt``): what a config built in code must pass to run as one read from a file would."""
    try:
        check_fields(config)
    except FieldError as err:
        raise err.under(where) from None
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value):
            check_config(value, f"{where}.{field.name}" if where else field.name)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _annotation_text(tp: Any) -> str:
    """A field annotation as a user reads it: ``int``, ``float | None``, ``flat | upright``, ``list[int]``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        return " | ".join(str(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " | ".join("None" if a is type(None) else _annotation_text(a) for a in args)
    if origin in (tuple, list):
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return f"list[{_annotation_text(args[0])}]"
        return f"list[{', '.join(_annotation_text(a) for a in args)}]" if args else "list"
    return _type_name(tp)


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against the annotation ``tp`` and convert it (ints to floats, lists to tuples)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except ConfigError as err:
                errors.append(str(err))
        raise ConfigError(f"{where}: {value!r} matches none of {' | '.join(_type_name(a) for a in args)}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of {list(args)}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, got {type(value).__name__} {value!r}")
        return from_dict(tp, value, where)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__} {value!r}")
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if origin is tuple and args:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
            return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        converted = [_coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(converted) if origin is tuple else converted
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {type(value).__name__} {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {type(value).__name__} {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {type(value).__name__} {value!r}")
        return value
    if isinstance(tp, type) and not isinstance(value, tp):
        raise ConfigError(f"{where}: expected {tp.__name__}, got {type(value).__name__} {value!r}")
    return value


def from_dict(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a (nested) mapping, strictly.

    Unknown keys raise ``ConfigError`` naming the key and the valid ones; values are type-checked
    against the field annotations (nested dataclasses recurse) and then against every rule
    declared on the fields (``check_fields``), a ``FieldError`` naming the key under ``where``.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in fields]
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(
            f"unknown config key {prefix}{unknown[0]!s}; valid keys{' of ' + where if where else ''}: "
            f"{', '.join(sorted(fields))}"
        )
    kwargs = {}
    for name, value in data.items():
        key = f"{where}.{name}" if where else name
        kwargs[name] = _coerce(value, hints[name], key)
    try:
        config = cls(**kwargs)
        check_fields(config)  # every rule of its own fields (nested configs were checked when built)
    except FieldError as err:  # name the key under where the config was built
        raise err.under(where) from None
    except ConfigError:
        raise
    except (ValueError, TypeError) as err:
        # a dataclass's own __post_init__ check that raised something else: say which config it was
        raise ConfigError(f"{where or cls.__name__}: {err}") from err
    return config


def to_dict(config: Any) -> dict[str, Any]:
    """The plain nested dict of a config dataclass (tuples become lists), for YAML/JSON output."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (list, tuple)):
            return [plain(v) for v in value]
        return value

    return plain(config)


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Recursive dict merge: mappings merge key by key, anything else in ``override`` replaces."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


@functools.cache
def _yaml_loader():
    """PyYAML's SafeLoader, plus ``1e-3`` (no dot) read as a float."""
    import yaml

    class Loader(yaml.SafeLoader):
        def construct_mapping(self, node, deep=False):
            # a key given twice is a mistake (PyYAML keeps the last one silently): refuse it
            if isinstance(node, yaml.MappingNode):
                self.flatten_mapping(node)
                seen = {}
                for key_node, _ in node.value:
                    if isinstance(key_node, yaml.ScalarNode):
                        key = self.construct_object(key_node)
                        try:
                            hash(key)
                        except TypeError:
                            continue
                        if key in seen:
                            raise yaml.constructor.ConstructorError(
                                "while constructing a mapping", node.start_mark,
                                f"found duplicate key {key!r} (first at line {seen[key] + 1})", key_node.start_mark)
                        seen[key] = key_node.start_mark.line
            return super().construct_mapping(node, deep=deep)

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    return Loader


def yaml_value(text: str) -> Any:
    """``yaml.safe_load`` that also reads ``1e-3`` as a float (YAML 1.1, and so PyYAML, wants
    ``1.0e-3``; a researcher typing ``train.lr=1e-3`` means the number)."""
    import yaml

    return yaml.load(text, Loader=_yaml_loader())  # noqa: S506 (a SafeLoader subclass)


#: Deepest nesting of mappings and lists a config may have (the deepest real config has 5 levels);
#: deeper text is refused before the parser recurses into it (20,000 levels overflow the stack).
MAX_YAML_DEPTH = 64


def _yaml_problem(err: Exception) -> str:
    """One line from a PyYAML error: its problem and where (line, column; 1-based)."""
    problem = getattr(err, "problem", None) or str(err).strip().splitlines()[-1]
    mark = getattr(err, "problem_mark", None) or getattr(err, "context_mark", None)
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    context = getattr(err, "context", None)
    text = f"{where}{problem}" + (f" ({context})" if context and "duplicate" in str(problem) else "")
    return " ".join(text.split())


def _nesting_depth(text: str) -> int:
    """An upper bound of the flow/block nesting of YAML ``text``: the deepest run of ``[``/``{``
    and the deepest indentation (in steps of one space), whichever is larger; cheap, no parser."""
    depth = deepest = 0
    for char in text:
        if char in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif char in "]}":
            depth = max(0, depth - 1)
    indents = [len(line) - len(line.lstrip(" ")) for line in text.splitlines() if line.strip()]
    return max(deepest, max(indents, default=0) // 2)


def parse_yaml_text(text: str, what: str) -> Any:
    """``yaml_value`` of ``text`` with every failure as one ``ConfigError`` naming ``what`` (a
    file or an override) and the problem: syntax errors, tabs, control characters (NUL), unknown
    tags (``!!python/object``), duplicate keys, nesting deeper than ``MAX_YAML_DEPTH``."""
    import yaml

    if "\x00" in text:
        raise ConfigError(f"{what}: holds a NUL byte (binary data, not YAML text)")
    if _nesting_depth(text) > MAX_YAML_DEPTH:
        raise ConfigError(f"{what}: nested more than {MAX_YAML_DEPTH} levels deep; a config is a few levels of mappings")
    try:
        return yaml_value(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{what}: not valid YAML: {_yaml_problem(err)}") from None
    except RecursionError:
        raise ConfigError(f"{what}: nested too deeply to parse; a config is a few levels of mappings") from None


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """Turn ``["a.b=3", "c=true"]`` into ``{"a": {"b": 3}, "c": True}`` (values parsed as YAML)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form key=value (e.g. evo.population_size=8)")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(part.strip() for part in parts):
            raise ConfigError(f"override {item!r}: the key {key!r} has an empty part; write e.g. evo.population_size=8")
        value = parse_yaml_text(text, f"override {item!r}") if text else ""
        node = out
        for depth, part in enumerate(parts[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {'.'.join(parts[:depth + 1])} was set to a value by an earlier "
                                  "override, so it has no keys; drop one of the two")
        if isinstance(node.get(parts[-1]), dict):
            raise ConfigError(f"override {item!r}: {key} already has keys set by an earlier override; drop one of the two")
        node[parts[-1]] = value
    return out


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; an empty file is an empty mapping."""
    return dict(read_yaml_mapping(path, "config file"))


def read_yaml_mapping(path: str | Path, what: str = "file") -> Mapping[str, Any]:
    """The YAML mapping in ``path``, every failure one ``ConfigError`` naming the file: missing,
    a directory, unreadable, binary or not UTF-8 (UTF-16 included), malformed YAML
    (``parse_yaml_text``), or not a mapping at the top level. An empty file is an empty mapping."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{what} {path} is a directory; give the path of a YAML file")
    if not path.is_file():
        raise ConfigError(f"{what} {path} does not exist")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ConfigError(f"{what} {path} cannot be read: {err.strerror or err}") from None
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise ConfigError(f"{what} {path} is UTF-16 text; save it as UTF-8")
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise ConfigError(f"{what} {path} holds a NUL byte (at byte {nul}): it is binary data (or UTF-16 "
                          "without a byte-order mark), not YAML text; save it as UTF-8 YAML")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{what} {path} is not UTF-8 text (byte {err.start} is {raw[err.start]:#04x}); "
                          "it is binary or in another encoding: save it as UTF-8 YAML") from None
    data = parse_yaml_text(text, f"{what} {path}")
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{what} {path} must hold a mapping at the top level, not {type(data).__name__}")
    return data


def replace(config: T, **changes: Any) -> T:
    """``dataclasses.replace`` for frozen configs."""
    return dataclasses.replace(config, **changes)


def field_docs(cls: type) -> dict[str, str]:
    """The docstring of each field of dataclass ``cls`` (the string literal right after it), one
    line each (whitespace collapsed); a field without one maps to ""."""
    import ast
    import inspect
    import textwrap

    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError, SyntaxError):
        return {f.name: "" for f in dataclasses.fields(cls)}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs: dict[str, str] = {}
    for node, after in zip(body, body[1:] + [None]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            text = ""
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str):
                text = " ".join(after.value.value.split())
            docs[node.target.id] = text
    return {f.name: docs.get(f.name, "") for f in dataclasses.fields(cls)}


def describe(cls: type, prefix: str = "", instance: Any = None) -> list[tuple[str, str, str, str]]:
    """(key path, type, default, docstring) of every leaf field of dataclass ``cls``, depth first;
    defaults are those of ``instance`` when given (e.g. a preset), else the class's."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    rows = []
    for f in dataclasses.fields(cls):
        value = getattr(instance, f.name) if instance is not None else (
            f.default if f.default is not dataclasses.MISSING else
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)  # type: ignore[misc]
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.extend(describe(tp, f"{prefix}{f.name}.", value))
            continue
        shown = to_dict(value) if dataclasses.is_dataclass(value) else value
        if isinstance(shown, tuple):
            shown = list(shown)
        rows.append((f"{prefix}{f.name}", _annotation_text(tp), "null" if shown is None else str(shown), docs[f.name]))
    return rows
