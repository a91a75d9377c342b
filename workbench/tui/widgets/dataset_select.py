"""A dataset choice: "all" and every dataset of the workspace, read from the store in a worker."""

from __future__ import annotations

from textual.message import Message
from textual.widgets import Select

from ..common import thread_worker


class DatasetSelect(Select[str]):
    """Offers `all_label` (value `all_value`) at once and the workspace's datasets once read; `reload()` reads them
    again, keeping the choice while it is still offered. A `DatasetSelect.Read` message bubbles to the screen once
    the choices are in (with the store's problem, if any)."""

    class Read(Message):
        def __init__(self, select: DatasetSelect, names: list[str], problem: str | None):
            super().__init__()
            self.select, self.names, self.problem = select, names, problem

        @property
        def control(self) -> DatasetSelect:
            return self.select

    def __init__(self, all_value: str, all_label: str, id: str = "dataset", **kwargs):
        super().__init__([(all_label, all_value)], value=all_value, id=id, allow_blank=False, compact=True,
                         **kwargs)
        self.all_value, self.all_label = all_value, all_label
        self.names: list[str] | None = None  # the datasets offered, once read

    def on_mount(self) -> None:
        self._read()

    def reload(self) -> None:
        if self.is_mounted:  # else the read of `on_mount` comes
            self._read()

    @thread_worker("dataset-names", ask_before_quit=False)
    def _read(self) -> None:
        from ..data_access import dataset_names

        names, problem = dataset_names()
        self.post_message(self.Read(self, names, problem))

    def on_dataset_select_read(self, message: Read) -> None:
        if message.select is not self:
            return
        current = self.value
        options = [(self.all_label, self.all_value)] + [(n, n) for n in message.names]
        self.set_options(options)
        self.value = current if current in [v for _, v in options] else self.all_value
        self.names = list(message.names)
