"""Pictures and interactive views of a plan: a PNG (``picture``) and a browser view
(``view``, with the ``view`` extra: ``pip install icgrasp_ros[view]``)."""
