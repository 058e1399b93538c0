"""The formation graph: who follows whom, as a directed graph from each follower to its leader(s).

A robot with ``follows == ()`` is a lead robot (it drives its own motion profile); every other robot follows
one leader (separation-bearing control) or two (separation-separation control). :func:`check_graph` refuses a
follower whose leader is not in the formation and a cycle; :func:`order` gives the robots leaders first (a
topological order), :func:`depth` each robot's distance in links from a lead robot.
"""

from __future__ import annotations

from fidtrack.vision.errors import UsageError


def check_graph(follows: dict[int, tuple[int, ...]], where: str = "formation") -> None:
    """Raise :class:`UsageError` (one line) on a leader not in the formation, a robot following itself, or a
    cycle (named as ``a -> b -> a``).

    Parameters
    ----------
    follows : dict
        Robot id -> the ids it follows (empty for a lead robot).
    """
    for rid, leaders in follows.items():
        for lead in leaders:
            if lead == rid:
                raise UsageError(f"{where}: robot {rid} follows itself")
            if lead not in follows:
                raise UsageError(f"{where}: robot {rid} follows robot {lead}, which is not in the formation "
                                 f"(robots: {', '.join(map(str, sorted(follows)))})")
    if not any(not v for v in follows.values()):
        cyc = _find_cycle(follows)
        raise UsageError(f"{where}: no lead robot (every robot follows another)"
                         + (f"; robots {' -> '.join(map(str, cyc))} form a cycle" if cyc else ""))
    cyc = _find_cycle(follows)
    if cyc:
        raise UsageError(f"{where}: the formation graph has a cycle: robots {' -> '.join(map(str, cyc))} (each "
                          "follows the next)")


def _find_cycle(follows) -> list[int] | None:
    """One cycle of the graph as a list of ids ending where it starts, or None (depth-first search)."""
    state: dict[int, int] = {}  # 1: on the current path, 2: done
    path: list[int] = []

    def visit(r):
        state[r] = 1
        path.append(r)
        for lead in follows.get(r, ()):
            if state.get(lead) == 1:
                return path[path.index(lead):] + [lead]
            if state.get(lead) is None and lead in follows:
                c = visit(lead)
                if c:
                    return c
        state[r] = 2
        path.pop()
        return None

    for r in sorted(follows):
        if state.get(r) is None:
            c = visit(r)
            if c:
                return c
    return None


def order(follows: dict[int, tuple[int, ...]]) -> list[int]:
    """The robot ids with every leader before its followers (ties by id): the order a step computes the
    robots' commands in, so a follower's truth baseline can use its leader's command of the same step."""
    out, placed = [], set()
    while len(out) < len(follows):
        ready = [r for r in sorted(follows) if r not in placed and all(lead in placed for lead in follows[r])]
        if not ready:
            raise UsageError(f"formation graph has a cycle: {_find_cycle(follows)}")
        out += ready
        placed.update(ready)
    return out


def depth(follows: dict[int, tuple[int, ...]]) -> dict[int, int]:
    """Robot id -> links from a lead robot (0 for a lead robot; a follower of two leaders: 1 + the deeper)."""
    d: dict[int, int] = {}
    for r in order(follows):
        d[r] = 0 if not follows[r] else 1 + max(d[lead] for lead in follows[r])
    return d
