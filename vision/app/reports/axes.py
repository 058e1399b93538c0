"""The finishing touches every report plot gets before it is saved: tick labels that are the values, and
axis labels that say their scale."""

from __future__ import annotations


def finish_axes(fig) -> None:
    """On every axis of ``fig``: no offset or multiplier text (matplotlib's ``+1e3`` beside the ticks: the
    tick labels are the plotted values themselves), and the label saying "log scale" exactly when the axis
    is logarithmic (added inside its unit's parentheses, or removed from a linear axis)."""
    from matplotlib.ticker import ScalarFormatter

    for ax in fig.axes:
        for axis, scale, get, put in ((ax.xaxis, ax.get_xscale(), ax.get_xlabel, ax.set_xlabel),
                                      (ax.yaxis, ax.get_yscale(), ax.get_ylabel, ax.set_ylabel)):
            fmt = axis.get_major_formatter()
            if isinstance(fmt, ScalarFormatter):
                fmt.set_useOffset(False)
                fmt.set_scientific(False)
            label = get()
            if not label:
                continue
            if scale == "log" and "log scale" not in label:
                label = label[:-1] + ", log scale)" if label.endswith(")") else label + " (log scale)"
            elif scale != "log" and "log scale" in label:
                label = label.replace(", log scale", "").replace(" (log scale)", "")
            put(label)
