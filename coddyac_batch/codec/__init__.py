"""The codec proper: the encoder's passes and the decoder, the tasks both hand to a scheduler,
temporal segments, the user's settings and random access to a decoded archive.

Everything here is built from the stage packages (``pca``, ``connectivity``, ``predict``,
``entropy``, ``patches``, ``ratecontrol``, ``archive``, ``readers``) and never imported by them;
a change to the method's order of passes lands here, a change to one stage's math lands there.
"""
