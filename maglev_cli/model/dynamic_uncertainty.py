"""Dynamic uncertainty given by name: the standard forms wired into the interconnection.

A spec block ``{name: D, kind: input_multiplicative, weight: W, at: u}`` asks
for the perturbed system ``G (I + W Delta)`` at the input ``u`` of the
plant's block, as MATLAB's ``G*(1 + W*ultidyn(...))`` would. Each form adds
one exogenous input ``w_<name>`` (width: W's inputs), one error
``z_<name>`` and a full complex block ``Delta: z -> w`` (a complex scalar
when it is 1 x 1), with ``d = W w``:

==============================  =====================================  ========================
kind                            perturbed system                        wiring
==============================  =====================================  ========================
``input_multiplicative``        ``G (I + W Delta)``                     u_p = u + d,   z = u
``inverse_input_multiplicative`` ``G (I + W Delta)^-1``                 u_p = u - d,   z = u_p
``output_multiplicative``       ``(I + W Delta) G``                     y_p = y + d,   z = y
``inverse_output_multiplicative`` ``(I + W Delta)^-1 G``                y_p = y - d,   z = y_p
``additive``                    ``G + W Delta``                         y_p = y + d,   z = u
==============================  =====================================  ========================

``u`` is the block's perturbed input (``at``, or its only input), ``y`` its
output. Several forms on one block apply in list order, the later one
nearest to the block (two input forms at ``u``: ``G (I + W2 D2)(I + W1 D1)``). The weight acts on the w side (``d = W w``), so the channel sizes
follow from W alone and W may be MIMO; ``|W(j omega)|`` is the relative (or,
for ``additive``, absolute) size of the modelled error at each frequency.

Why here and not python-control: python-control has no uncertain systems;
the forms are a rewrite of the spec's named-signal interconnection (new
signals, sums and one weight block each) before it is assembled
(:func:`maglev_cli.model.interconnect.assemble`), so the generalized plant,
its channel order and every later stage are the same as for hand wiring.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import control as ct

from maglev_cli.errors import SpecError
from maglev_cli.spec import BlockConnection, InterconnectionSpec, UncertaintyBlockSpec
from maglev_cli.spec.interconnection import DYNAMIC_UNCERTAINTY_KINDS, SIGNAL_DECL, SIGNAL_REF

_INPUT_SIDE = ("input_multiplicative", "inverse_input_multiplicative", "additive")


def wire_dynamic_uncertainty(
    ic: InterconnectionSpec,
    uncertainty: Sequence[UncertaintyBlockSpec],
    systems: Mapping[str, ct.StateSpace],
) -> tuple[InterconnectionSpec, list[UncertaintyBlockSpec], dict[str, int]]:
    """Replace every named dynamic-uncertainty block by its channels, sums and weight block.

    Parameters
    ----------
    ic : InterconnectionSpec
        The spec's interconnection.
    uncertainty : sequence of UncertaintyBlockSpec
        The spec's block list (named forms and plain blocks, in order).
    systems : mapping of str to control.StateSpace
        The built systems by name (the weights); the plant is ``"plant"``.

    Returns
    -------
    interconnection : InterconnectionSpec
        With ``w_<name>`` in ``exogenous``, ``z_<name>`` in ``errors``, one weight block per form
        appended to ``blocks`` and the sums of the table above.
    uncertainty : list of UncertaintyBlockSpec
        The same list with each named form replaced by a plain block (``complex_full``, or
        ``complex_scalar`` when 1 x 1) over ``w_<name>`` and ``z_<name>``.
    added : dict of str to int
        Key path of each added weight block and sum (``interconnection.blocks[3]``,
        ``interconnection.sums.u__Delta_I``) -> the index of its entry in ``uncertainty``
        (to name that entry in errors about the weight's sizes).

    Raises
    ------
    SpecError
        An unknown weight or system, a system that is not in exactly one block, an ``at``
        that is not an input (or the output) of that block, or a new signal name that the
        interconnection already uses; each names the block's key (``uncertainty[i].at``).
    """
    out_unc: list[UncertaintyBlockSpec] = []
    added: dict[str, int] = {}
    for i, b in enumerate(uncertainty):
        if b.kind not in DYNAMIC_UNCERTAINTY_KINDS:
            out_unc.append(b)
            continue
        before = dict(ic.sums)
        ic, block = _wire_one(ic, b, i, systems)
        added[f"interconnection.blocks[{len(ic.blocks) - 1}]"] = i
        for name, terms in ic.sums.items():
            if before.get(name) != terms:
                added[f"interconnection.sums.{name}"] = i
        out_unc.append(block)
    return ic, out_unc, added


def _signal_names(ic: InterconnectionSpec) -> set[str]:
    names = {SIGNAL_DECL.match(t)["name"] for t in list(ic.exogenous) + list(ic.control)}
    names |= {c.output for c in ic.blocks}
    return names | set(ic.sums)


def _wire_one(ic: InterconnectionSpec, b: UncertaintyBlockSpec, i: int, systems):
    key = f"uncertainty[{i}]"
    if b.weight not in systems or b.weight == "plant":
        known = ", ".join(sorted(k for k in systems if k != "plant"))
        raise SpecError(f"{key}.weight", f"{b.weight!r} is not a name in systems (have: {known or 'none'})")
    target = b.system or "plant"
    uses = [j for j, c in enumerate(ic.blocks) if c.system == target]
    if len(uses) != 1:
        raise SpecError(f"{key}.system" if b.system else key,
                        f"system {target!r} must appear in exactly one interconnection block (found {len(uses)}); "
                        "name the perturbed one with system:")
    j = uses[0]
    conn = ic.blocks[j]
    W = systems[b.weight]
    n_w = W.ninputs
    w_name, z_name, d_name = f"w_{b.name}", f"z_{b.name}", f"d_{b.name}"
    taken = _signal_names(ic)
    new_names = [w_name, z_name, d_name]
    sums = dict(ic.sums)
    blocks = list(ic.blocks)
    if b.kind in _INPUT_SIDE:
        entries = list(conn.input)
        if b.at is None:
            if len(entries) != 1:
                raise SpecError(f"{key}.at", f"block {target!r} has inputs {entries}: name the perturbed one with at:")
            k = 0
        elif b.at in entries:
            k = entries.index(b.at)
        elif sum(e.startswith(f"{b.at}__") for e in entries) == 1:
            # an earlier named form at the same input replaced it by "<at>__<name>": perturb that one
            k = next(i for i, e in enumerate(entries) if e.startswith(f"{b.at}__"))
        else:
            raise SpecError(f"{key}.at", f"{b.at!r} is not an input of the {target!r} block (its inputs: {entries})")
        u_ref = entries[k]
        if b.kind == "additive":
            y_nom = f"{conn.output}__nominal_{b.name}"
            new_names.append(y_nom)
            _check_free(taken, new_names, key)
            blocks[j] = conn.model_copy(update={"output": y_nom})
            sums[conn.output] = [y_nom, d_name]
            sums[z_name] = [u_ref]
        else:
            u_p = f"{SIGNAL_REF.match(u_ref)['name']}__{b.name}"
            new_names.append(u_p)
            _check_free(taken, new_names, key)
            entries[k] = u_p
            blocks[j] = conn.model_copy(update={"input": entries})
            if b.kind == "input_multiplicative":
                sums[u_p] = [u_ref, d_name]
                sums[z_name] = [u_ref]
            else:
                sums[u_p] = [u_ref, f"-{d_name}"]
                sums[z_name] = [u_p]
    else:
        if b.at is not None and b.at != conn.output:
            raise SpecError(f"{key}.at", f"{b.at!r} is not the output of the {target!r} block ({conn.output!r}); "
                            "output forms perturb the block's output")
        y_nom = f"{conn.output}__nominal_{b.name}"
        new_names.append(y_nom)
        _check_free(taken, new_names, key)
        blocks[j] = conn.model_copy(update={"output": y_nom})
        if b.kind == "output_multiplicative":
            sums[conn.output] = [y_nom, d_name]
            sums[z_name] = [y_nom]
        else:
            sums[conn.output] = [y_nom, f"-{d_name}"]
            sums[z_name] = [conn.output]
    blocks.append(BlockConnection(system=b.weight, input=w_name, output=d_name))
    new_ic = ic.model_copy(update={
        "exogenous": list(ic.exogenous) + [w_name if n_w == 1 else f"{w_name}[{n_w}]"],
        "errors": list(ic.errors) + [z_name],
        "blocks": blocks,
        "sums": sums,
    })
    scalar = n_w == 1 and W.noutputs == 1
    block = UncertaintyBlockSpec(
        name=b.name, kind="complex_scalar" if scalar else "complex_full", w=w_name, z=z_name,
        source=b.source or f"{b.kind} at {target}, weight {b.weight}",
    )
    return new_ic, block


def _check_free(taken: set[str], names: list[str], key: str) -> None:
    clash = [n for n in names if n in taken]
    if clash:
        raise SpecError(key, f"the signal {clash[0]!r} this block adds is already used in the interconnection; "
                        "rename the signal or the block")
