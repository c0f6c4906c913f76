# SPDX-License-Identifier: GPL-2.0-or-later
"""What every aht algorithm shares: translation, instances, icon, help, and the core's errors as
QgsProcessingException."""
from contextlib import contextmanager

from qgis.core import QgsProcessingAlgorithm, QgsProcessingException
from qgis.PyQt.QtCore import QCoreApplication, QUrl
from qgis.PyQt.QtGui import QIcon

from .core import Cancelled, InputError, OutputError
from .resource_paths import ICON, help_page, help_source, short_help


class AhtAlgorithm(QgsProcessingAlgorithm):
    """The base of the provider's algorithms; each subclass names itself, and its help is built from
    help/<name()>.md by `make package`: the page help/<name()>.html and the panel's help/<name()>.short.html."""

    def tr(self, text):
        return QCoreApplication.translate(type(self).__name__, text)

    def createInstance(self):  # noqa: N802 - QGIS API
        return type(self)()

    def icon(self):
        return QIcon(str(ICON))

    def helpUrl(self):  # noqa: N802 - QGIS API
        """The file:// URL of the algorithm's page; run from the source tree, where no page was built, its
        Markdown source; else none."""
        for path in (help_page(self.name()), help_source(self.name())):
            if path.is_file():
                return QUrl.fromLocalFile(str(path)).toString()
        return ""

    def shortHelpString(self):  # noqa: N802 - QGIS API
        """The help panel's text (a part of the page, about two screens), then the link to the whole page."""
        short = short_help(self.name())
        text = (self.tr(short.read_text(encoding="utf-8").rstrip()) if short.is_file()
                else f"<p>{self.shortDescription()}</p>")
        url = self.helpUrl()
        if url:
            text += self.tr('<p><a href="{}">The whole help</a>: every parameter, the outputs, examples '
                            "(also the Help button).</p>").format(url)
        return text


@contextmanager
def core_errors(tr=None, parameter=None, names=None):
    """The core's errors inside the block as QgsProcessingException: InputError and OutputError with
    their own message (after "<parameter>: " when a parameter is named), Cancelled as "Cancelled:
    nothing was written." (the core writes atomically, so a cancelled run leaves no partial file).
    tr: the algorithm's, so the message is translated in its context. names: {core name: parameter
    name}; a message that starts with a core name ("percent: ...") names the parameter instead."""
    try:
        yield
    except (InputError, OutputError) as error:
        message = named(error, names)
        raise QgsProcessingException(f"{parameter}: {message}" if parameter else message) from None
    except Cancelled:
        translate = tr or (lambda text: QCoreApplication.translate("AhtAlgorithm", text))
        raise QgsProcessingException(translate("Cancelled: nothing was written.")) from None


def named(error, names=None):
    """The core's message, naming the parameter where it starts with a core name in `names`
    ({core name: parameter name}): "percent: expected..." -> "PERCENT: expected..."."""
    message = str(error)
    core_name = message.partition(":")[0]
    if names and core_name in names:
        message = names[core_name] + message[len(core_name):]
    return message
