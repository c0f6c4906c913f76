# SPDX-License-Identifier: GPL-2.0-or-later
"""What every aht algorithm shares: translation, instances, icon, help, and the core's errors as
QgsProcessingException."""
from contextlib import contextmanager

from qgis.core import QgsProcessingAlgorithm, QgsProcessingException
from qgis.PyQt.QtCore import QCoreApplication, QUrl
from qgis.PyQt.QtGui import QIcon

from .core import Cancelled, InputError, OutputError
from .resource_paths import HELP, HELP_PAGES, ICON


class AhtAlgorithm(QgsProcessingAlgorithm):
    """The base of the provider's algorithms; each subclass names itself, and its help page is
    help/<name()>.html."""

    def tr(self, text):
        return QCoreApplication.translate(type(self).__name__, text)

    def createInstance(self):  # noqa: N802 - QGIS API
        return type(self)()

    def icon(self):
        return QIcon(str(ICON))

    def helpUrl(self):  # noqa: N802 - QGIS API
        return QUrl.fromLocalFile(str(HELP)).toString() if HELP.is_file() else ""

    def shortHelpString(self):  # noqa: N802 - QGIS API
        page = HELP_PAGES / f"{self.name()}.html"
        return self.tr(page.read_text(encoding="utf-8").rstrip()) if page.is_file() else ""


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
