"""Per-joint state kept in Python floats, shown as a read-only numpy array made only when read.

The simulator's per-step code works element by element on Python floats (for six joints numpy's call overhead is
most of the work) and steps a thousand times per simulated second, while the arrays are read far less often
(at a SYNC, by tests): converting both ways at every step cost more than the physics it carried.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class FloatState:
    """A descriptor: ``obj.name`` is a read-only array of the list ``obj._name_values``, cached until it changes.

    Assigning an array (or any sequence) stores a copy. The per-step code sets ``_name_values`` to a new list and
    ``_name_array`` to None itself. The array is read-only so that writing into it in place, which the list would
    not see, fails loudly instead.
    """

    def __set_name__(self, owner: type, name: str) -> None:
        self._values = f"_{name}_values"
        self._array = f"_{name}_array"

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        if obj is None:
            return self
        array = getattr(obj, self._array, None)
        if array is None:
            array = np.array(getattr(obj, self._values), dtype=float)
            array.setflags(write=False)
            setattr(obj, self._array, array)
        return array

    def __set__(self, obj: Any, value: Any) -> None:
        array = np.array(value, dtype=float)
        setattr(obj, self._values, array.tolist())
        array.setflags(write=False)
        setattr(obj, self._array, array)
