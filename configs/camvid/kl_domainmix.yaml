# kl_cutmix.yaml with DomainMix samples.
_base_: [kl_cutmix.yaml, ../parts/domainmix.yaml]
name: camvid-kl-domainmix
