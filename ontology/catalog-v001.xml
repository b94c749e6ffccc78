<?xml version="1.0" encoding="UTF-8" standalone="no"?>
<!-- Maps the ontology's owl:imports to the local file, so that OWL tools (Protégé, the OWL API)
     never fetch it from the network. mtrr-kg itself loads both files directly. -->
<catalog prefer="public" xmlns="urn:oasis:names:tc:entity:xmlns:xml:catalog">
    <uri name="https://w3id.org/mtrr/imports" uri="imports.ttl"/>
</catalog>
