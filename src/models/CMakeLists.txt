# fibertune_models: the policies (pi0.5, OpenVLA-OFT) and the RADIO teacher.
