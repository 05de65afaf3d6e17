"""The one YAML reader for files of an agent folder (config.yml, args.yml, env_kwargs.yml): limits first.

rl_zoo3 writes its YAML with ``yaml.dump`` of an ``OrderedDict``, i.e. with the
``!!python/object/apply:collections.OrderedDict`` tag; ``safe_yaml_load`` reads safe YAML plus that tag and
nothing else (it never constructs arbitrary Python objects). A folder is untrusted input, so before anything is
constructed:

- the file is read up to ``max_bytes`` (more is refused; its size on disk is not trusted);
- nesting deeper than ``max_depth`` is refused while composing, before Python's recursion limit is near;
- the composed document is measured *as if its aliases were expanded* (nodes plus scalar characters, and the
  depth an alias can add): a billion-laughs file (358 bytes that expand to 10^9 items) is refused in
  milliseconds, as is an alias that contains itself. Plain aliases within the caps are read as usual.

Every refusal is one :class:`~robust_rl.errors.UserError` that quotes at most a short prefix of the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from robust_rl.errors import UserError, short

ORDERED_DICT_TAG = "tag:yaml.org,2002:python/object/apply:collections.OrderedDict"


@dataclass(frozen=True)
class YamlLimits:
    """Caps for an agent folder's YAML. rl_zoo3's files are 0.5-3 KB, nest 4 levels and use no aliases."""

    max_bytes: int = 256 << 10
    max_depth: int = 32
    max_expanded: int = 1 << 20  # nodes + scalar characters, with every alias expanded
    max_aliases: int = 1000


DEFAULT_YAML_LIMITS = YamlLimits()
_FIX = "only plain YAML and rl_zoo3's OrderedDict tag are read, within the caps for agent folders"


class _Refused(Exception):
    """Raised inside the loader; turned into a UserError naming the file."""


class _FolderLoader(yaml.SafeLoader):
    """SafeLoader plus rl_zoo3's OrderedDict tag, with a nesting cap while composing."""

    max_depth = DEFAULT_YAML_LIMITS.max_depth

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > self.max_depth:
                raise _Refused(f"nests deeper than {self.max_depth} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _ordered_dict(loader: _FolderLoader, node: yaml.Node) -> dict:
    args = loader.construct_sequence(node, deep=True)  # [[ [key, value], ... ]]
    pairs = args[0] if args else []
    if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 for p in pairs):
        raise yaml.constructor.ConstructorError(None, None, "OrderedDict tag without a list of [key, value] pairs",
                                                node.start_mark)
    try:
        return {k: v for k, v in pairs}
    except TypeError:  # an unhashable key
        raise yaml.constructor.ConstructorError(None, None, "OrderedDict key that is not a plain value",
                                                node.start_mark) from None


_FolderLoader.add_constructor(ORDERED_DICT_TAG, _ordered_dict)


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    return []


def measure(root: yaml.Node, limits: YamlLimits = DEFAULT_YAML_LIMITS) -> tuple[int, int]:
    """(expanded size, expanded depth) of a composed document; _Refused past the caps or for a cycle.

    An alias is the very node its anchor names, so a node met twice counts twice (that is the expansion) but
    is measured once (memo): linear in the file. A node met again while it is still being measured is a cycle.
    The walk itself only recurses as deep as the composed (capped) nesting."""
    memo: dict[int, tuple[int, int]] = {}
    open_nodes: set[int] = set()
    shared = 0

    def walk(node: yaml.Node) -> tuple[int, int]:
        nonlocal shared
        key = id(node)
        if key in memo:
            shared += 1
            if shared > limits.max_aliases:
                raise _Refused(f"uses more than {limits.max_aliases} aliases")
            return memo[key]
        if key in open_nodes:
            raise _Refused("holds an alias that contains itself")
        open_nodes.add(key)
        size, depth = (1 + len(node.value), 1) if isinstance(node, yaml.ScalarNode) else (1, 1)
        for child in _children(node):
            child_size, child_depth = walk(child)
            size, depth = size + child_size, max(depth, child_depth + 1)
            if size > limits.max_expanded:
                raise _Refused(f"expands to more than {limits.max_expanded} nodes and characters through its "
                               "aliases (an alias bomb?)")
            if depth > limits.max_depth:
                raise _Refused(f"nests deeper than {limits.max_depth} levels through its aliases")
        open_nodes.discard(key)
        memo[key] = (size, depth)
        return size, depth

    return walk(root)


def _read_capped(path: Path, max_bytes: int) -> str:
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise UserError(f"cannot read {str(path)!r} ({type(exc).__name__}); check the agent folder") from None
    if len(raw) > max_bytes:
        raise UserError(f"{str(path)!r} is over the {max_bytes >> 10} KiB cap for an agent folder's YAML; rl_zoo3 "
                        "writes a few KB: remove what it did not write")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{str(path)!r} is not UTF-8 text; an agent folder's YAML is what rl_zoo3 wrote") from None


def safe_yaml_load(path: str | Path, limits: YamlLimits = DEFAULT_YAML_LIMITS) -> Any:
    """Parse an agent folder's YAML file under ``limits`` (see the module docstring); one-line UserError for
    anything else. An empty file is None, as with ``yaml.safe_load``."""
    path = Path(path)
    text = _read_capped(path, limits.max_bytes)
    loader = _FolderLoader(text)
    loader.max_depth = limits.max_depth
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        measure(node, limits)
        return loader.construct_document(node)
    except _Refused as exc:
        raise UserError(f"{str(path)!r} {exc}; {_FIX}") from None
    except yaml.YAMLError as exc:
        what = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"cannot read {str(path)!r} ({short(what, 160)}); {_FIX}") from None
    except ValueError as exc:  # the constructors' int()/float()/base64 on a scalar: a 5000-digit integer
        raise UserError(f"cannot read {str(path)!r}: a value cannot be read ({short(str(exc), 120)}); "
                        f"{_FIX}") from None
    finally:
        loader.dispose()


__all__ = ["DEFAULT_YAML_LIMITS", "ORDERED_DICT_TAG", "YamlLimits", "measure", "safe_yaml_load"]
