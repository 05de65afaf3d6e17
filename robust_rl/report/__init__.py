"""Presentation: a sweep's report (tables, figures, the document), agents side by side, and attack videos."""

__all__ = ["record_attack_video", "report"]


def __getattr__(name):  # matplotlib, and the video machinery's optional imageio, load only when asked for
    if name == "record_attack_video":
        from robust_rl.report.video import record_attack_video

        return record_attack_video
    if name == "report":  # the function, not the module robust_rl.report.report
        from robust_rl.report.report import report

        return report
    raise AttributeError(name)
