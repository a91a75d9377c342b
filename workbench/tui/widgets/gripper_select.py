"""The gripper choice of the screens: every gripper of the workspace, on the active one."""

from __future__ import annotations

from textual.widgets import Select


def gripper_options() -> tuple[list[tuple[str, str]], str | None]:
    """(label, name) choices of every gripper, and a problem message if a configuration could not be read."""
    from ...errors import WorkbenchError
    from ...gripper import available

    try:
        grippers = available()
    except WorkbenchError as exc:
        return [("default", "default")], str(exc)
    return [(name, name) for name in sorted(grippers)], None


class GripperSelect(Select[str]):
    """A compact Select of the grippers. It starts on the active gripper and follows it when the active one
    changes (Datasets screen); otherwise an operator's own choice on this screen stays."""

    def __init__(self, active: str, id: str = "gripper", **kwargs):
        options, self.problem = gripper_options()
        names = [v for _, v in options]
        super().__init__(options, id=id, allow_blank=False, compact=True,
                         value=active if active in names else names[0], **kwargs)
        self.followed = active  # the active gripper this choice last followed

    @property
    def gripper(self) -> str | None:
        """The chosen gripper's name."""
        return self.value if isinstance(self.value, str) else None

    def reload(self, active: str, follow_active: bool = True) -> str | None:
        """Offer every gripper again, keeping the choice unless the active gripper changed (then on it);
        returns a problem reading the configurations, if any."""
        if not self.is_mounted:
            return self.problem  # just made, from the files as they are
        options, self.problem = gripper_options()
        names = [v for _, v in options]
        current = self.gripper
        self.set_options(options)
        if follow_active and (current is None or active != self.followed):
            current = active
        if current not in names:
            current = names[0] if names else None
        if current is not None:
            self.value = current
        self.followed = active
        return self.problem
