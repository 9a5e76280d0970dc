"""Integer model -> header-only C, rendered from the Jinja2 templates in templates/c/.

Each layer kind has one template (`layer.template`) with two macros: `tables` (its
`static const` data) and `body` (its part of `NAME_forward_q`). This module only turns a
layer object's integers into C text; what the C computes is decided in the templates and
must equal the layer's `forward` in layers.py. Same model in, same bytes out: nothing
here depends on time, paths or dict order.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import jinja2
import numpy as np

from hypersnn_codegen import __version__
from hypersnn_codegen.errors import HypersnnError
from hypersnn_codegen.model.layers import ACTION, SPIKES, Slot, counter_ctype, index_ctype
from hypersnn_codegen.model.layers.cformat import LINE_WIDTH
from hypersnn_codegen.model.layers.ctypes import CTYPE_BYTES
from hypersnn_codegen.model.layers.float_linear import AVR_MAX_OBJECT
from hypersnn_codegen.model.reference import Model
from hypersnn_codegen.codegen.resources import runtime_dir, template_dir

RUNTIME_HEADER = "hypersnn_runtime.h"
_RUNTIME_VERSION = re.compile(r"^#define HYPERSNN_RUNTIME_VERSION (\d+)$", re.M)


def runtime_version(runtime: str) -> int:
    """The version the runtime header defines; the model header refuses (#error) any other."""
    m = _RUNTIME_VERSION.search(runtime)
    if m is None:  # pragma: no cover - the shipped runtime defines it
        raise HypersnnError(f"{RUNTIME_HEADER} defines no HYPERSNN_RUNTIME_VERSION")
    return int(m.group(1))

# C99/C11 and C++ keywords, and names the generated code itself uses, cannot be model names.
_RESERVED = set("""
auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef
union unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic
_Generic _Noreturn _Static_assert _Thread_local alignas alignof and and_eq asm bitand bitor
bool catch char8_t char16_t char32_t class compl concept consteval constexpr constinit
const_cast co_await co_return co_yield decltype delete dynamic_cast explicit export false
friend mutable namespace new noexcept not not_eq nullptr operator or or_eq private protected
public reinterpret_cast requires static_assert static_cast template this thread_local throw
true try typeid typename using virtual wchar_t xor xor_eq
""".split())
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


_RESERVED_PREFIXES = ("hsnn_", "hypersnn_")  # the runtime's symbols and macros (any case)


def check_name(name: str) -> str:
    """A model name for the C: an identifier, not a keyword, not reserved (one-line error)."""
    if not isinstance(name, str) or not _IDENT.match(name):
        raise HypersnnError(f"invalid --name {name!r}: a model name must be a C identifier "
                            "(ASCII letters, digits and '_', not starting with a digit)")
    if name in _RESERVED:
        raise HypersnnError(f"invalid --name {name!r}: it is a C or C++ keyword")
    if name.lower().startswith(_RESERVED_PREFIXES):
        raise HypersnnError(f"invalid --name {name!r}: names starting with 'hsnn_' or 'hypersnn_' "
                            "(in any case) are reserved for the runtime")
    if name.startswith("_"):
        raise HypersnnError(f"invalid --name {name!r}: C reserves file-scope names starting with '_' "
                            "(and NAME_... macros would start with '_' and a capital)")
    if len(name) > 48:
        raise HypersnnError(f"invalid --name {name[:20]!r}...: {len(name)} characters, at most 48")
    return name


def macro_prefix(name: str) -> str:
    """The prefix of a model's macros (NAME_N_INPUTS, ...) and header guard, unique per
    exact name. A name without upper-case letters keeps the prefix it always had, the name
    in upper case (snn8_hdc -> SNN8_HDC). Any other name gets that followed by "_c" and the
    mask of its upper-case characters in lower-case hexadecimal, bit k for character k
    (Policy -> POLICY_c1, snn8_T4 -> SNN8_T4_c20), so Policy and policy no longer share
    macros. No two names share a prefix: the first lower-case letter of an encoded prefix is
    its "c", which the prefix of a name without upper-case letters never contains, and the
    mask gives the name back."""
    mask = sum(1 << k for k, ch in enumerate(name) if "A" <= ch <= "Z")
    return f"{name.upper()}_c{mask:x}" if mask else name.upper()


def default_name(path: str | os.PathLike) -> str:
    """The checkpoint's file stem made into a lower-case C identifier: snn8-hdc.pt ->
    snn8_hdc, snn8-T4.pt -> snn8_t4 (lower case, so that its macros are plain NAME_...:
    only a --name with capitals gets the case mark of macro_prefix)."""
    stem = re.sub(r"[^a-z0-9_]", "_", Path(path).stem.lower()) or "model"
    if stem[0].isdigit():
        stem = "m_" + stem
    if stem in _RESERVED or stem.startswith("_") or stem.lower().startswith(_RESERVED_PREFIXES):
        stem = "model_" + stem.lstrip("_")
    return check_name(stem[:48])


def comment_text(text: str) -> str:
    """Text from a checkpoint made safe for a C comment: printable ASCII, no comment ends."""
    safe = "".join(ch if 32 <= ord(ch) < 127 else "?" for ch in str(text))
    return safe.replace("*/", "*?").replace("/*", "/?")[:200]


# ----------------------------------------------------------------------- rendering

def c_signature(head: str, params: list[str]) -> str:
    """`head(a, b)` on one line where it fits in LINE_WIDTH columns, else one parameter a
    line (a function declaration or call alike)."""
    line = f"{head}({', '.join(params)})"
    if len(line) <= LINE_WIDTH or not params:
        return line
    return head + "(\n" + ",\n".join(" " * 8 + p for p in params) + ")"


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(template_dir())),
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                             trim_blocks=False, lstrip_blocks=False, autoescape=False)
    env.filters["macro_prefix"] = macro_prefix  # for templates rendered from a name alone
    env.filters["signature"] = c_signature
    return env


def _loop_bound(model: Model) -> int:
    """The largest count a loop of the model's C reaches, and the largest index it computes:
    the inputs, the actions and what each layer's loops reach (for spiking layers the
    T * width spike positions t * width + j, which bound the active spike lists and the HDC
    positions too)."""
    return max([model.n_inputs, model.n_actions] + [layer.loop_bound() for layer in model.layers])


def _active_columns(model: Model) -> tuple[int, str]:
    """(entries, C type) of the forward function's list of active spike columns: the most
    any layer keeps (T * n_in of the widest spike-input layer), each an input index."""
    cols = [c for c in (layer.active_columns() for layer in model.layers) if c is not None]
    return max([n for n, _ in cols] + [1]), index_ctype(max([i for _, i in cols] + [0]))


def _layer_views(env: jinja2.Environment, model: Model, name: str) -> list[dict]:
    """Every layer's view (layer.view), with the template module that renders it."""
    counter = counter_ctype(_loop_bound(model))  # every loop counter and index local of the C
    active_type = _active_columns(model)[1]
    layers = model.layers

    def partial(live):  # a layer's live outputs as C indices, or None when all are live
        if live is None or live.all():
            return None
        return [int(v) for v in np.flatnonzero(live)] or [0]  # C has no empty arrays: compute one for nothing

    lives = [partial(live) if layer.computes_live_only else None
             for layer, live in zip(layers, model.live_outputs())]
    # spike counts instead of trains where the next layer reads only counts (with T = 1 a
    # count is the spike: nothing to gain, and the code stays as it was)
    counts = [k + 1 < len(layers) and layer.gives == SPIKES and getattr(layer, "T", 1) > 1
              and layers[k + 1].reads_counts for k, layer in enumerate(layers)]
    views = []
    previous = "obs"
    for k, (layer, number) in enumerate(zip(layers, model.numbers)):
        slot = Slot(name=name, number=number, input=previous, output=layer.c_output(number),
                    counter=counter, active_type=active_type, live_out=lives[k],
                    live_in=lives[k - 1] if k > 0 else None,
                    counts_in=k > 0 and counts[k - 1], counts_out=counts[k])
        views.append(_with_variant(dict(layer.view(slot), module=env.get_template(layer.template).module,
                                        returns="int" if layer.gives == ACTION else "void")))
        previous = slot.output
    return views


def _with_variant(view: dict) -> dict:
    """A layer whose view names a `variant` {"macro", "overrides"} has two forms in the
    header, chosen by the preprocessor: the view's where the macro is nonzero, else the view
    with the overrides (templates/c/model.h.j2 writes both, between #if and #else). The
    second form is put under view["variant"]["view"]."""
    variant = view.get("variant")
    if not variant:
        return view
    return dict(view, variant=dict(variant, view=dict(view, **variant["overrides"], variant=None)))


def _calls(views: list[dict], n_inputs: int) -> tuple[list[dict], list[tuple[str, str, int]]]:
    """Each layer's function as the model template writes and calls it, and the members of
    the scratch struct (C type, name, count).

    A layer function reads its input (the model's `obs`, or the previous layer's output)
    and writes its output `buffer`, both passed as arrays: `NAME_l1(s0, s1)` (`params`,
    `args`; the stack entries pass their locals). Its other working arrays (`scratch` in
    its view, such as the active-column list) are locals of the function (`work`): passed
    in as an array instead, the list cost GCC two instructions per stored spike on a
    Cortex-M4 (its address recomputed at each store; LunarLander snn8-T4 act 23,550 ->
    24,049 instructions). A layer with working arrays therefore has a second function for
    the entries on the caller's scratch struct, `NAME_l1_scratch(s->s0, s->s1, s->active)`
    (`scratch_prefix`, `scratch_params`, `scratch_args`), the same body with those arrays
    as parameters. So NAME_SCRATCH_BYTES is the working memory of one action; arrays of
    the same name (the active-column list) are one member, as large as the largest use."""
    members: dict[str, tuple[str, int]] = {}

    def member(ctype: str, var: str, count: int) -> None:
        old = members.get(var)
        assert old is None or old[0] == ctype, f"scratch member {var}: {old[0]} and {ctype}"
        members[var] = (ctype, max(count, old[1] if old else 0))

    def signature_of(v: dict, arrays: dict, buffer, scratch) -> tuple[list, list, list, list]:
        params, args = [], []
        if "input" in v:
            ctype, count = arrays[v["input"]]
            params.append(f"const {ctype} {v['input']}[{count}]")
            args.append(v["input"])
        if buffer:
            params.append(f"{buffer[0]} {v['output']}[{buffer[1]}]")
            args.append(v["output"])
        work = [f"{ctype} {var}[{count}]" for ctype, var, count in scratch]
        return params, args, work, [var for _, var, _ in scratch]

    # the action entries' arrays (the scratch struct's members) and the trace entries' own,
    # which differ where a layer passes spike counts in the one and spike trains in the other
    arrays = {"obs": ("float", n_inputs)}  # the C array each name holds: (type, count)
    trace_arrays = dict(arrays)
    for v in views:
        if v.get("buffer"):
            arrays[v["output"]] = v["buffer"]
            trace_arrays[v["output"]] = v.get("trace_buffer", v["buffer"])
            member(v["buffer"][0], v["output"], v["buffer"][1])
    calls = []
    for v in views:
        scratch = v.get("scratch", [])
        for ctype, var, count in scratch:
            member(ctype, var, count)
        params, args, work, work_args = signature_of(v, arrays, v.get("buffer"), scratch)
        trace_params, _, trace_work, _ = signature_of(v, trace_arrays, v.get("trace_buffer", v.get("buffer")),
                                                      v.get("trace_scratch", scratch))
        variant = v.get("variant")
        if variant and "scratch" in variant["overrides"]:  # the second form's own locals
            small = signature_of(v, arrays, v.get("buffer"), variant["overrides"]["scratch"])[2]
            v = dict(v, variant=dict(variant, overrides=dict(variant["overrides"], work=small)))
        calls.append(_with_variant(dict(v, params=params, args=args, work=work, trace_params=trace_params,
                                        trace_work=trace_work,
                                        scratch_prefix=v["prefix"] + "_scratch" if work else v["prefix"],
                                        scratch_params=params + work,
                                        scratch_args=[a if a == "obs" else f"s->{a}" for a in args + work_args])))
    # widest element first: no padding between members (each offset is a multiple of every
    # later member's size), so sizeof is the sum rounded up to the widest element at most
    order = sorted(members.items(), key=lambda m: -CTYPE_BYTES[m[1][0]])
    return calls, [(ctype, var, count) for var, (ctype, count) in order]


def _buffers(calls: list[dict], members: list[tuple[str, str, int]]) -> list[tuple[str, str, int]]:
    """The scratch members that are layer outputs, in member order: the arrays the stack
    entries declare (the working arrays are locals of the layer functions)."""
    outputs = {c["output"] for c in calls if c.get("buffer")}
    return [m for m in members if m[1] in outputs]


def _trace_buffers(calls: list[dict], members: list[tuple[str, str, int]]) -> list[tuple[str, str, int]]:
    """The layer outputs the trace network declares: as _buffers, at their traced sizes."""
    sizes = {c["output"]: c.get("trace_buffer", c["buffer"]) for c in calls if c.get("buffer")}
    return [(sizes[var][0], var, sizes[var][1]) for _, var, _ in members if var in sizes]


def _scratch(members: list[tuple[str, str, int]]) -> dict:
    """NAME_SCRATCH_BYTES and NAME_SCRATCH_ALIGN: an upper bound of sizeof(NAME_scratch_t)
    on every target (a C type's alignment never exceeds its size), and that alignment."""
    align = max([CTYPE_BYTES[ctype] for ctype, _, _ in members] + [1])
    total = sum(CTYPE_BYTES[ctype] * count for ctype, _, count in members)
    return dict(scratch=members, scratch_bytes=-(-total // align) * align, scratch_align=align)


def _header_context(model: Model, name: str, source: str, views: list[dict]) -> dict:
    return dict(name=name, NAME=macro_prefix(name), guard=f"HYPERSNN_MODEL_{macro_prefix(name)}_H",
                runtime_version=runtime_version((runtime_dir() / RUNTIME_HEADER).read_text()),
                case_encoded=macro_prefix(name) != name.upper(),
                version=__version__, source=comment_text(source),
                task=comment_text(model.info.get("task", "")),
                config=comment_text(model.info.get("config", "")),
                n_inputs=model.n_inputs, n_actions=model.n_actions, trace_fields=model.trace_fields(),
                layers=views, counter=counter_ctype(_loop_bound(model)))


def _render_float(env: jinja2.Environment, model: Model, name: str, source: str) -> str:
    views = _layer_views(env, model, name)
    calls, members = _calls(views, model.n_inputs)
    ctx = _header_context(model, name, source, views)
    ctx.update(_scratch(members), network_layers=calls, buffers=_buffers(calls, members),
               trace_buffers=_trace_buffers(calls, members))
    return env.get_template("float_model.h.j2").render(ctx, last_output=views[-1]["output"])


def _render_integer(env: jinja2.Environment, model: Model, name: str, source: str) -> str:
    views = _layer_views(env, model, name)
    calls, members = _calls(views, model.n_inputs)  # the quantizer's xq: the network's input
    first, second = model.layers[0], model.layers[1]
    ctx = _header_context(model, name, source, views)
    ctx.update(_scratch(members), buffers=_buffers(calls[1:], members),
               trace_buffers=_trace_buffers(calls[1:], members), input_bits=first.bits,
               weight_bits=second.weight_bits, T=second.T, input_ctype=first.ctype, input_layer=views[0],
               network_layers=calls[1:])
    return env.get_template("model.h.j2").render(ctx)


_TABLE = re.compile(r"^static const (\w+) (\w+)((?:\[\d+\])+) HSNN_FLASH", re.M)
AVR_MAX_TABLES = 65535  # pgm_read_* (16-bit addresses) reach only the first 64 KB of flash


_BRANCH = re.compile(r"^#(if|ifdef|ifndef|else|endif)\b\s*(\w*)", re.M)
AVR_MACROS = {"HSNN_DSP": 0, "HSNN_SPLIT_WIDE": 0}  # what the runtime sets on AVR


def table_sizes(header: str, macros: dict[str, int] | None = None) -> list[tuple[int, str]]:
    """(bytes, name) of every flash table the header declares, read from the declarations.
    macros: the values of `#if NAME` conditions (a layer's two forms, render._with_variant):
    tables in the branch those values exclude are left out; any other branch counts."""
    macros = macros or {}
    active, stack, sizes = True, [], []
    pos = 0
    for m in list(_BRANCH.finditer(header)) + [None]:
        end = m.start() if m else len(header)
        if active:
            for ctype, table, dims in _TABLE.findall(header, pos, end):
                n = CTYPE_BYTES[ctype]
                for d in re.findall(r"\d+", dims):
                    n *= int(d)
                sizes.append((n, table))
        if m is None:
            break
        pos = m.end()
        kind, name = m.group(1), m.group(2)
        if kind in ("if", "ifdef", "ifndef"):
            value = macros.get(name) if kind == "if" else None
            stack.append((active, value))
            active = active and value != 0
        elif kind == "else" and stack:
            outer, value = stack[-1]
            active = outer and value != 1
        elif kind == "endif" and stack:
            active = stack.pop()[0]
    return sizes


def avr_table_problem(header: str) -> str | None:
    """Why the header's tables cannot be built for AVR, or None: its largest table exceeds
    avr-gcc's object size limit, or the tables together exceed what pgm_read_* can address."""
    sizes = table_sizes(header, AVR_MACROS)
    if not sizes:
        return None
    n, table = max(sizes)
    total = sum(size for size, _ in sizes)
    if n > AVR_MAX_OBJECT:
        return f"table {table} is {n} bytes; avr-gcc allows at most {AVR_MAX_OBJECT} bytes per object"
    if total > AVR_MAX_TABLES:
        return (f"the tables take {total} bytes; pgm_read_* on AVR reaches only the first "
                f"{AVR_MAX_TABLES + 1} bytes of flash")
    return None


def _avr_object_check(header: str, name: str) -> str:
    """A header avr_table_problem rejects gets an #error for AVR saying so (in place of
    avr-gcc's "size of array is too large", or of silently wrong reads beyond 64 KB); other
    headers are unchanged."""
    problem = avr_table_problem(header)
    if problem is None:
        return header
    check = ("#if defined(__AVR__)\n"
             f"#error \"{name}.h: {problem} (export a narrower network for AVR)\"\n#endif\n")
    return re.sub(r'^(#include "hypersnn_runtime\.h"[^\n]*\n)', lambda m: m.group(1) + check, header, count=1,
                  flags=re.M)


def render(model: Model, name: str, source: str = "") -> dict[str, str]:
    """{file name: text} for the exported directory: NAME.h and the runtime header it
    includes. A model with an integer entry (its first layer makes integers) has act_q."""
    check_name(name)
    env = _environment()
    header = (_render_integer if model.integer_entry else _render_float)(env, model, name, source)
    header = _avr_object_check(re.sub(r"\n{3,}", "\n\n", header), name)
    runtime = (runtime_dir() / RUNTIME_HEADER).read_text()
    return {f"{name}.h": header, RUNTIME_HEADER: runtime}


def render_shim(model: Model, name: str) -> str:
    fields = model.trace_fields()
    return _environment().get_template("verify_shim.c.j2").render(
        name=name, NAME=macro_prefix(name), trace_fields=fields, trace_len=sum(f.size for f in fields),
        integer=model.integer_entry)


def render_harness(model: Model, name: str) -> str:
    """The microcontroller test firmware's main (templates/c/mcu_harness.c.j2) for the model
    exported as `name`: it runs the trace and action entries on the compiled-in inputs."""
    return _environment().get_template("mcu_harness.c.j2").render(
        name=name, trace_fields=model.trace_fields(), integer=model.integer_entry)


def write_files(files: dict[str, str], out_dir: str | os.PathLike) -> list[Path]:
    """Write the exported set into out_dir all-or-nothing (fileio.write_set): NAME.h is the
    commit file, renamed after the runtime header it includes, so a new NAME.h is never
    without its runtime."""
    from hypersnn_codegen.fileio import write_set

    models = [f for f in files if f != RUNTIME_HEADER]
    return write_set(files, out_dir, commit=models[-1] if models else RUNTIME_HEADER)
