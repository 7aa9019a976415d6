"""Settings shared by every test folder.

Under CI (``CI`` set, as the project's CI runs ``bash .ci/run``) hypothesis draws the same
examples every run (``derandomize``): a property test that fails there fails on every run, and
a green main stays green until its code changes. Local runs keep exploring new examples (and
replay the failures they found, from ``.hypothesis/``).
"""

import os

from hypothesis import settings

settings.register_profile('ci', derandomize=True, database=None, print_blob=True)
if os.environ.get('CI'):
    settings.load_profile('ci')
