"""What every frame source shares: the context-manager protocol, the frame-time list and the declared
capabilities (``None`` on a source that has none), so callers read ``source.embedded_poses`` directly."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np

from analyzer.records import Frame, Intrinsics, PoseSeries
from analyzer.sources.palette import PaletteDecoder


class SourceBase:
    """``with source:`` closes the source at the end; ``frame_times_ns()`` returns ``self._times``.

    Sources that open a file per pass keep nothing open and need not override :meth:`close`.
    Capabilities a source has override the class defaults below in ``__init__`` (or, for
    ``temperature_c`` and ``palette``, :func:`analyzer.sources.open_source` sets them from the ``[source]``
    table). Every decoded image goes through :meth:`levels` (palette -> white-hot levels).
    """

    _times: np.ndarray | None
    embedded_poses: PoseSeries | None = None  # telemetry carried by the input itself (stills, bags)
    intrinsics: Intrinsics | None = None  # calibration carried by the input (bag CameraInfo)
    temperature_c: tuple[float, float] | None = None  # (gain, offset): raw counts -> degrees Celsius
    files: list[Path] | None = None  # one file per frame (image folders, stills), in frame order
    palette: PaletteDecoder | None = None  # how the pixels encode temperature (None: white-hot)

    def levels(self, image: np.ndarray, where: object) -> np.ndarray:
        """A decoded image (gray, or BGR(A) as decoded) as white-hot levels ``(H, W)``."""
        if self.palette is None:
            self.palette = PaletteDecoder()
        return self.palette(image, where)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Nothing stays open between frames."""

    def frame_times_ns(self) -> np.ndarray:
        assert self._times is not None
        return self._times

    def __iter__(self) -> Iterator[Frame]:
        """Every frame in order: each source defines its own."""
        raise NotImplementedError(f"{type(self).__name__} defines no frames")

    def frames(self, keep: Callable[[int], bool]) -> Iterator[Frame]:
        """The frames whose index ``keep`` accepts (asked once per frame, in order). A source that can pass
        over a frame more cheaply than reading it (video: grab without conversion) overrides this."""
        return (frame for frame in self if keep(frame.index))
