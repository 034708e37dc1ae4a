"""docs/config.md, generated from the declarations (autopilot.config.schema).

    python -m autopilot.config.reference > docs/config.md

A unit test compares the file with `reference_markdown()`, so the reference cannot drift
from the code that reads the files.
"""

from __future__ import annotations

from autopilot.config.schema import FLOAT, INT, SECTIONS, VECTOR, Param, Section

_SCOPES = {
    "controller": "config/autopilot.toml; a profile file may lay its own values over it",
    "autopilot": "config/autopilot.toml",
    "profile": "every profile file (config/profiles/*.toml)",
    "baseline": "baseline profiles (config/profiles/baseline.toml)",
}

_INTRO = """\
# Configuration reference

Generated from the declarations in `autopilot/config/schema.py` by
`python -m autopilot.config.reference > docs/config.md`; a test fails when this file is out of
date. Each key is declared once there — TOML key, type, default, range, unit, description and,
for the parameters a ground station may change, the MAVLink id — and the same declaration is
used by the TOML loader, by the MAVLink parameter protocol (docs/gcs.md, "Parameters": same
names, same ranges) and by this page.

Files:

- `config/autopilot.toml` (`auv-autopilot --config`): every table below except `[profile]`
  and `[baseline.*]`.
- `config/profiles/<name>.toml` (docs/controller.md, "Comparison of profiles"): `[profile]`
  and only the keys a profile changes in the controller tables (`[model]` … `[limits]`,
  `[join]`); a baseline profile adds `[baseline.*]`. The profile's values are laid over the
  configuration's, key by key.
- Runtime state (saved parameters, the stored mission) is not configuration: it lives in the
  state directory (docs/autopilot.md, "State directory").

Reading a file, in order: every key is checked against its declaration (type, range; a
required key must be present; a key nobody declared is refused, so a misspelt key never
passes silently), then the rules that tie several keys together:

- `model.added_mass` is axisymmetric (second and third entries equal) and describes a slender
  body (first entry below the second, so m12 < 0);
- `rates.inner_hz` is an integer multiple of `rates.control_hz`;
- `failsafe.stale_state_timeout` covers at least two control periods (2 / `control_hz`);
- `failsafe.depth_min` is below `failsafe.depth_max` (when the depth limit is on);
- `[mission]` is a valid envelope (autopilot.guidance.envelope): `min_depth_m < max_depth_m`,
  `min_speed <= cruise_speed <= max_speed` and `min_speed <= max_speed · cos(max_climb_angle_deg)`
  (every climb within the limit can be flown: climbs are flown slower so |v_r| <= max_speed).

An error names the file, the line and the key, e.g.
`config/autopilot.toml:28: gains.k_p1 must be in [0.01, 100], got -1.0`. A PARAM_SET over
MAVLink is checked by the same declarations and rules, and a rejected value leaves the old
one in force.

Types: *number* (a TOML integer or float), *integer*, *true/false*, *string*, *one of* (a
string from the list; over MAVLink its index), *N numbers* (a list; over MAVLink one parameter
per entry, `_X`, `_Y`, `_Z`). Ranges: `[a, b]` closed, `(a, b)` open, `> 0` positive; a range
applies to each entry of a list. Units are SI unless the key says otherwise (`_deg`).
"""


def _value(p: Param, value) -> str:
    if p.kind == VECTOR:
        return "[" + ", ".join(f"{v:g}" for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return f"{value:g}"


def _row(p: Param) -> str:
    default = "required" if p.required else f"`{_value(p, p.default)}`"
    rng = p.range.text() if p.kind in (FLOAT, INT, VECTOR) and p.range.text() != "any" else ""
    mavlink = ", ".join(f"`{n}`" for n in p.mavlink_names())
    return f"| `{p.name}` | {p.type_text()} | {default} | {rng} | {p.unit} | {mavlink} | {cell(p.doc)} |"


def cell(text: str) -> str:
    """`text` safe inside a markdown table cell (|T| would end the cell)."""
    return text.replace("|", "\\|")


def _section(s: Section) -> list[str]:
    need = "required" if s.required else "optional"
    lines = [f"## `[{s.path}]`", "", f"{s.doc} *In {_SCOPES[s.scope]}; {need}.*", ""]
    if s.params:
        lines += ["| key | type | default | range | unit | MAVLink | description |",
                  "|---|---|---|---|---|---|---|", *(_row(p) for p in s.params), ""]
    return lines


def reference_markdown() -> str:
    lines = [_INTRO]
    for s in SECTIONS:
        lines += _section(s)
    return "\n".join(lines).rstrip("\n") + "\n"


if __name__ == "__main__":
    print(reference_markdown(), end="")
