"""The command line's kinds of argument, as the settings see them: a flag that overrides one settings field
(Setting: its help is the field's docstring, its default the field's), an argument that is not a setting
(Arg), the argparse types of a few, and the overrides the flags given make (`overrides`, which every command
uses; load_settings merges them into layout.yaml's tree). pipeline/__main__.py's table is made of them."""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field

from .load import load_settings, properties
from .settings import Settings


@dataclass(frozen=True)
class Arg:
    """An argument that is not a setting (a file, a mode, a developer tool's knob): add_argument's words."""
    flags: tuple[str, ...]
    kw: dict

    def add_to(self, sp: argparse.ArgumentParser) -> None:
        sp.add_argument(*self.flags, **self.kw)


def arg(*flags: str, **kw) -> Arg:
    return Arg(flags, kw)


@dataclass(frozen=True)
class Setting:
    """A flag that overrides one settings field, by its key in layout.yaml ("coverage.states", "seed",
    "scenarios[i].train"). Its help is the field's docstring and its default the field's, both read from
    pipeline/config/settings.py; it stays None unless given, so that the layout's layout.yaml still decides. The
    parsed value is named as the field is (`--rate` is task_rate_per_hour): one name per knob."""
    flag: str
    key: str
    kw: dict = field(default_factory=dict)
    note: str = ""                                 # what the flag means here, before the field's docstring

    @property
    def dest(self) -> str:
        return self.key.rsplit(".", 1)[-1]

    def add_to(self, sp: argparse.ArgumentParser) -> None:
        default, doc = describe(self.key)
        text = f"{self.note + ': ' if self.note else ''}{doc} (settings {self.key}; default {shown(default)})"
        metavar = {} if "choices" in self.kw else {"metavar": self.flag.lstrip("-").replace("-", "_").upper()}
        sp.add_argument(self.flag, dest=self.dest, default=None, help=text.replace("%", "%%"), **{**metavar, **self.kw})


def setting(flag: str, key: str, note: str = "", **kw) -> Setting:
    return Setting(flag, key, kw, note)


def describe(key: str) -> tuple[object, str]:
    """The default and the docstring of the settings field at `key` (a scenario's: the first default one's)."""
    value, cls, name = Settings(), Settings, key
    for part in key.split("."):
        name = part.removesuffix("[i]")
        cls, value = type(value), getattr(value, name)
        value = value[0] if part.endswith("[i]") else value
    return value, " ".join(properties(cls)[name].get("description", "").split())


def shown(value) -> str:
    """A default as its flag is written: lists comma-separated."""
    return ",".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def counts(text: str) -> tuple[int, ...]:
    """'1,2,3' -> (1, 2, 3): positive integers, for argparse (which prints the message and exits 2)."""
    try:
        out = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        out = ()
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(f"found {text!r}; expected positive integers, comma-separated")
    return out


def orientation(text: str):
    """'auto' or degrees, for --orientation."""
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"found {text!r}; expected auto or degrees from the map's x axis") from None


def on_off(text: str) -> bool:
    """'on' or 'off', for a flag that switches a setting (--battery)."""
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"found {text!r}; expected on or off")
    return text == "on"


def overrides(args, leave: tuple[str, ...] = ()) -> dict:
    """The settings flags given, as load_settings' nested overrides ({"serve": {"port": 9000}}, {"seed": 3}):
    the one way every command turns its flags into settings. `leave`: the keys of flags that this use of the
    command does not read (simulate's --seeds in one shift). Comma-separated counts become lists, as
    layout.yaml writes them; the `scenarios[i]` flags become the scenarios list (scenarios_of)."""
    out: dict = {}
    each: dict = {}                                  # the scenarios[i] flags given, by field name
    for a in args.entry.args:
        if not isinstance(a, Setting) or a.key in leave or (value := getattr(args, a.dest)) is None:
            continue
        value = list(value) if isinstance(value, tuple) else value
        section, _, name = a.key.rpartition(".")
        if section == "scenarios[i]":
            each[name] = value
        else:
            (out.setdefault(section, {}) if section else out)[name] = value
    if each:
        out["scenarios"] = scenarios_of(each, load_settings(args.layout).scenarios)
    return out


def scenarios_of(given: dict, base) -> list[dict]:
    """The scenarios[i] flags given, as the settings' scenarios list. Without vehicles or pending: the
    layout's scenarios (`base`), each with the other values given (--train, --test); with either, one
    scenario named v<V>p<P>, the count not given taken from the layout's first scenario."""
    rest = {k: v for k, v in given.items() if k not in ("vehicles", "pending")}
    if "vehicles" not in given and "pending" not in given:
        return [{"name": s.name, "vehicles": s.vehicles, "pending": s.pending, **rest} for s in base]
    v, p = given.get("vehicles", base[0].vehicles), given.get("pending", base[0].pending)
    return [{"name": f"v{v}p{p}", "vehicles": v, "pending": p, **rest}]
