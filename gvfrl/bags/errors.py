"""The bag pipeline's error type."""

from __future__ import annotations

__all__ = ["BagError"]


class BagError(Exception):
    """A bag cannot be processed: names the bag, the topic and the time where known.

    Attributes:
        bag: the bag's path (str); topic: the topic involved or None; time: seconds since the
        bag's start (or None); reason: the bare message.
    """

    def __init__(self, bag, reason: str, topic: str | None = None, time: float | None = None):
        self.bag = str(bag)
        self.topic = topic
        self.time = time
        self.reason = reason
        where = f"bag {self.bag}"
        if topic:
            where += f", topic {topic}"
        if time is not None:
            where += f", t={time:.3f} s"
        super().__init__(f"{where}: {reason}")

    def __reduce__(self):
        return (type(self), (self.bag, self.reason, self.topic, self.time))
