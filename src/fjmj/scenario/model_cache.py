"""The MjModels that loading compiled to check a scenario's MJCF, kept for the first plant of
that MJCF so that it does not compile the same text again.

Loading a scenario on the MuJoCo plant compiles its MJCF once (`checks.checked_model`) and
puts the model in `CHECKED_MODELS` under that text; `Scenario.build_plant` takes it out.
A plant owns its model (it may change its fields), so each model is handed out once and a
later plant of the same text compiles its own. The same text always compiles to the same
model, so which loading put it there does not matter. The cache holds the models of the
last `MAX_MODELS` texts; an older one is dropped, and its plant compiles again.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

#: Most models held at once (the 7-link arm's MjModel is about 35 kB).
MAX_MODELS = 8


class ModelCache:
    """Compiled models keyed by their MJCF text, each handed out once (thread-safe)."""

    def __init__(self, size: int = MAX_MODELS) -> None:
        self._size = size
        self._models: OrderedDict[str, object] = OrderedDict()
        self._lock = threading.Lock()

    def put(self, xml: str, model) -> None:
        """Keep `model`, compiled from `xml` and held by no one, for the next `take` of
        `xml` (replacing a model already kept for it)."""
        with self._lock:
            self._models[xml] = model
            self._models.move_to_end(xml)
            while len(self._models) > self._size:
                self._models.popitem(last=False)

    def take(self, xml: str):
        """The model kept for `xml`, no longer kept, or None."""
        with self._lock:
            return self._models.pop(xml, None)

    def peek(self, xml: str):
        """The model kept for `xml`, still kept, or None."""
        with self._lock:
            return self._models.get(xml)


#: The models compiled while loading scenarios, until their first plant takes them.
CHECKED_MODELS = ModelCache()
