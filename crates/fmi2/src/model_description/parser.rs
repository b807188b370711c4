//! The single-pass streaming parser of `modelDescription.xml`.
//!
//! It walks quick-xml's borrowed event stream once (no DOM, no serde
//! indirection), so a 700 KB description with thousands of variables parses
//! in a few milliseconds. Attribute defaults follow the FMI 2.0 standard
//! (section 2.2.7): causality `local`, variability `continuous` for Real
//! (our choice: `discrete` for the other types, which cannot be continuous),
//! and `initial` from the causality x variability table.
//!
//! What cannot be represented (malformed XML, a number that is not one, an
//! unknown keyword, a missing required attribute, a variable without a type
//! element) is an error here. Everything that can be represented but is
//! wrong (an illegal causality/variability pair, duplicate names, dangling
//! indices, ...) is left to [`super::checks`], which needs the byte offsets
//! this parser records in a [`SourceMap`]. Schema-level deviations that do
//! not change the meaning (unknown attributes and elements, elements out of
//! order or repeated) are collected as they are met.

use std::borrow::Cow;
use std::cell::RefCell;
use std::collections::HashSet;
use std::str::FromStr;

use quick_xml::events::attributes::Attribute;
use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

use super::line_column;
use super::types::*;
use crate::error::Fmi2Error;

/// Byte offsets of the elements the checks report on, parallel to the
/// vectors of [`ModelDescription`].
#[derive(Debug, Default, Clone)]
pub(crate) struct SourceMap {
    /// `<fmiModelDescription>`.
    pub root: u64,
    /// `<CoSimulation>`.
    pub co_simulation: Option<u64>,
    /// `<DefaultExperiment>`.
    pub default_experiment: Option<u64>,
    /// `<ModelStructure>`.
    pub model_structure: u64,
    /// `<Outputs>` (the list element), when present.
    pub outputs_list: Option<u64>,
    /// `<InitialUnknowns>` (the list element), when present.
    pub initial_unknowns_list: Option<u64>,
    /// One per `model_variables` entry.
    pub variables: Vec<VariableSource>,
    /// One per `model_structure.outputs` entry.
    pub outputs: Vec<u64>,
    /// One per `model_structure.derivatives` entry.
    pub derivatives: Vec<u64>,
    /// One per `model_structure.initial_unknowns` entry.
    pub initial_unknowns: Vec<u64>,
    /// One per `type_definitions` entry.
    pub type_definitions: Vec<u64>,
}

/// Where a variable is and what it said before defaults were applied.
#[derive(Debug, Clone, Copy)]
pub(crate) struct VariableSource {
    /// `<ScalarVariable>`.
    pub offset: u64,
    /// The `initial` attribute as written (the typed variable holds the
    /// default when the written one is not allowed).
    pub explicit_initial: Option<Initial>,
}

/// A parsed document with what the checks need.
#[derive(Debug)]
pub(crate) struct Parsed {
    pub md: ModelDescription,
    pub sources: SourceMap,
    /// Schema-level deviations: (byte offset, message).
    pub schema: Vec<(u64, String)>,
}

/// Parses a document (see the module docs for what is an error).
pub(crate) fn parse(xml: &[u8]) -> Result<Parsed, Fmi2Error> {
    Parser::new(xml).parse_document()
}

type PResult<T> = Result<T, Fmi2Error>;

fn lossy(bytes: &[u8]) -> Cow<'_, str> {
    String::from_utf8_lossy(bytes)
}

/// Namespace declarations and `xsi:` attributes are allowed on any element.
fn is_namespace_attribute(name: &[u8]) -> bool {
    name == b"xmlns" || name.starts_with(b"xmlns:") || name.starts_with(b"xsi:")
}

/// The children of `<fmiModelDescription>` in schema order; `ModelExchange`
/// and `CoSimulation` share a rank (the schema lets them come in either order).
const ROOT_ORDER: &[(&[u8], usize)] = &[
    (b"ModelExchange", 0),
    (b"CoSimulation", 0),
    (b"UnitDefinitions", 1),
    (b"TypeDefinitions", 2),
    (b"LogCategories", 3),
    (b"DefaultExperiment", 4),
    (b"VendorAnnotations", 5),
    (b"ModelVariables", 6),
    (b"ModelStructure", 7),
];

/// The most attributes accepted on one element: FMI 2.0 defines at most
/// twelve on any element (the root's, `<Real>`'s), so a thousand leaves room for
/// namespaces and vendor attributes while bounding the problems one
/// element can produce.
const MAX_ATTRIBUTES: usize = 1000;

const ROOT_ATTRIBUTES: &[&[u8]] = &[
    b"fmiVersion",
    b"modelName",
    b"guid",
    b"description",
    b"author",
    b"version",
    b"copyright",
    b"license",
    b"generationTool",
    b"generationDateAndTime",
    b"variableNamingConvention",
    b"numberOfEventIndicators",
];

struct Parser<'a> {
    input: &'a [u8],
    reader: Reader<&'a [u8]>,
    /// Byte offset where the element being handled starts.
    element_pos: u64,
    /// Names of open elements, for "not closed" messages.
    open: Vec<String>,
    /// Schema-level deviations met so far.
    schema: RefCell<Vec<(u64, String)>>,
    sources: SourceMap,
}

impl<'a> Parser<'a> {
    fn new(input: &'a [u8]) -> Self {
        let mut reader = Reader::from_reader(input);
        let config = reader.config_mut();
        config.check_end_names = true;
        config.trim_text(false);
        Parser {
            input,
            reader,
            element_pos: 0,
            open: Vec::new(),
            schema: RefCell::new(Vec::new()),
            sources: SourceMap::default(),
        }
    }

    fn position(&self, offset: u64) -> (usize, usize) {
        line_column(self.input, usize::try_from(offset).unwrap_or(usize::MAX))
    }

    fn malformed_at(&self, offset: u64, message: String) -> Fmi2Error {
        let (line, column) = self.position(offset);
        Fmi2Error::MalformedXml {
            line,
            column,
            message,
        }
    }

    fn xml_error(&self, err: quick_xml::Error) -> Fmi2Error {
        let offset = match err {
            quick_xml::Error::Syntax(_) | quick_xml::Error::IllFormed(_) => {
                self.reader.error_position()
            }
            _ => self.element_pos,
        };
        self.malformed_at(offset, err.to_string())
    }

    fn attr_error(&self, err: quick_xml::events::attributes::AttrError) -> Fmi2Error {
        self.malformed_at(self.element_pos, err.to_string())
    }

    /// A schema violation at the current element that makes the document
    /// unusable.
    fn invalid(&self, message: impl Into<String>) -> Fmi2Error {
        let (line, column) = self.position(self.element_pos);
        Fmi2Error::InvalidModelDescription {
            line,
            column,
            message: message.into(),
        }
    }

    /// Records a schema-level deviation at the current element.
    fn schema_problem(&self, message: String) {
        self.schema.borrow_mut().push((self.element_pos, message));
    }

    /// Records an attribute the schema does not define for `element`.
    fn unknown_attribute(&self, element: &str, name: &[u8]) {
        if !is_namespace_attribute(name) {
            self.schema_problem(format!(
                "<{element}> has an attribute \"{}\" that FMI 2.0 does not define",
                lossy(name)
            ));
        }
    }

    /// Records a child element the schema does not allow in `parent`.
    fn unknown_element(&self, parent: &str, child: &[u8]) {
        self.schema_problem(format!(
            "<{}> is not allowed inside <{parent}> by FMI 2.0",
            lossy(child)
        ));
    }

    /// The `(name, unescaped value)` pairs of an element's attributes,
    /// borrowed from the element (no copy unless the value has escapes).
    fn attributes<'e>(&self, e: &'e BytesStart<'a>) -> PResult<Vec<(&'e [u8], Cow<'e, str>)>> {
        let mut out = Vec::with_capacity(8);
        for attr in self.checked_attributes(e)? {
            let value = attr.unescape_value().map_err(|err| self.xml_error(err))?;
            let Attribute { key, .. } = attr;
            out.push((key.into_inner(), value));
        }
        Ok(out)
    }

    /// Every attribute of `e`, refusing more than [`MAX_ATTRIBUTES`] and a
    /// name given twice. quick-xml's own duplicate check compares each
    /// attribute with every earlier one (100 000 attributes took 21 s), so
    /// it is off and duplicates are found here in linear time.
    fn checked_attributes<'e>(&self, e: &'e BytesStart<'a>) -> PResult<Vec<Attribute<'e>>> {
        let mut iter = e.attributes();
        iter.with_checks(false);
        let mut out: Vec<Attribute<'e>> = Vec::with_capacity(8);
        for attr in iter {
            let attr = attr.map_err(|err| self.attr_error(err))?;
            if out.len() == MAX_ATTRIBUTES {
                return Err(self.invalid(format!(
                    "<{}> has more than {MAX_ATTRIBUTES} attributes (FMI 2.0 defines at most \
                     12 on any element); refusing to read it",
                    lossy(e.name().as_ref()),
                )));
            }
            out.push(attr);
        }
        let duplicate = if out.len() <= 16 {
            // The usual handful: pairwise beats hashing.
            out.iter()
                .enumerate()
                .find(|(i, a)| out[..*i].iter().any(|b| b.key == a.key))
                .map(|(_, a)| a.key)
        } else {
            let mut seen = HashSet::with_capacity(out.len());
            out.iter().find(|a| !seen.insert(a.key)).map(|a| a.key)
        };
        if let Some(key) = duplicate {
            return Err(self.malformed_at(
                self.element_pos,
                format!(
                    "<{}> has the attribute \"{}\" more than once",
                    lossy(e.name().as_ref()),
                    lossy(key.as_ref())
                ),
            ));
        }
        Ok(out)
    }

    /// Records every attribute of `e` outside `known`.
    fn check_known_attributes(
        &self,
        element: &str,
        e: &BytesStart<'a>,
        known: &[&[u8]],
    ) -> PResult<()> {
        for attr in self.checked_attributes(e)? {
            let name = attr.key.into_inner();
            if !known.contains(&name) {
                self.unknown_attribute(element, name);
            }
        }
        Ok(())
    }

    fn parse_number<T: FromStr>(&self, element: &str, attr: &[u8], value: &str) -> PResult<T> {
        value.trim().parse::<T>().map_err(|_| {
            self.invalid(format!(
                "attribute {}=\"{}\" of <{}> is not a valid {}",
                lossy(attr),
                value,
                element,
                std::any::type_name::<T>()
            ))
        })
    }

    fn parse_bool(&self, element: &str, attr: &[u8], value: &str) -> PResult<bool> {
        match value.trim() {
            "true" | "1" => Ok(true),
            "false" | "0" => Ok(false),
            _ => Err(self.invalid(format!(
                "attribute {}=\"{}\" of <{}> is not a boolean (true/false)",
                lossy(attr),
                value,
                element
            ))),
        }
    }

    fn parse_keyword<T: FromStr<Err = String>>(&self, value: &str) -> PResult<T> {
        value.trim().parse::<T>().map_err(|m| self.invalid(m))
    }

    /// Reads events until the end of the current element, calling `on_child`
    /// for each child element. `on_child` must consume a non-empty child
    /// completely (via `children` or `skip`).
    fn children(
        &mut self,
        empty: bool,
        mut on_child: impl FnMut(&mut Self, BytesStart<'a>, bool) -> PResult<()>,
    ) -> PResult<()> {
        if empty {
            return Ok(());
        }
        loop {
            let pos = self.reader.buffer_position();
            let event = self.reader.read_event().map_err(|e| self.xml_error(e))?;
            match event {
                Event::Start(e) => {
                    self.element_pos = pos;
                    self.open.push(lossy(e.name().as_ref()).into_owned());
                    on_child(self, e, false)?;
                    self.open.pop();
                }
                Event::Empty(e) => {
                    self.element_pos = pos;
                    on_child(self, e, true)?;
                }
                Event::End(_) => return Ok(()),
                Event::Eof => {
                    let name = self.open.last().cloned().unwrap_or_default();
                    return Err(self.malformed_at(
                        pos,
                        format!("unexpected end of document: element <{name}> is not closed"),
                    ));
                }
                _ => {}
            }
        }
    }

    /// Skips the content of an element we do not interpret (annotations,
    /// vendor extensions).
    fn skip(&mut self, e: &BytesStart<'a>, empty: bool) -> PResult<()> {
        if !empty {
            self.reader
                .read_to_end(e.name())
                .map_err(|err| self.xml_error(err))?;
        }
        Ok(())
    }

    /// Skips an element the schema does not allow here, recording it.
    fn skip_unknown(&mut self, parent: &str, e: &BytesStart<'a>, empty: bool) -> PResult<()> {
        self.unknown_element(parent, e.name().as_ref());
        self.skip(e, empty)
    }

    fn parse_document(mut self) -> PResult<Parsed> {
        loop {
            let pos = self.reader.buffer_position();
            let event = self.reader.read_event().map_err(|e| self.xml_error(e))?;
            let (e, empty) = match event {
                Event::Start(e) | Event::Empty(e)
                    if e.name().as_ref() != b"fmiModelDescription" =>
                {
                    self.element_pos = pos;
                    return Err(self.invalid(format!(
                        "root element is <{}>, expected <fmiModelDescription>",
                        lossy(e.name().as_ref())
                    )));
                }
                Event::Start(e) => (e, false),
                Event::Empty(e) => (e, true),
                Event::Text(t) if !t.iter().all(u8::is_ascii_whitespace) => {
                    return Err(self.malformed_at(pos, "text before the root element".into()));
                }
                Event::Eof => {
                    return Err(self.malformed_at(pos, "the document has no root element".into()))
                }
                Event::End(_) => {
                    return Err(self.malformed_at(pos, "closing tag without opening tag".into()))
                }
                _ => continue,
            };
            self.element_pos = pos;
            self.sources.root = pos;
            if !empty {
                self.open.push("fmiModelDescription".into());
            }
            let md = self.parse_root(e, empty)?;
            self.expect_end_of_document()?;
            return Ok(Parsed {
                md,
                sources: self.sources,
                schema: self.schema.into_inner(),
            });
        }
    }

    fn expect_end_of_document(&mut self) -> PResult<()> {
        loop {
            let pos = self.reader.buffer_position();
            match self.reader.read_event().map_err(|e| self.xml_error(e))? {
                Event::Eof => return Ok(()),
                Event::Comment(_) | Event::PI(_) => {}
                Event::Text(t) if t.iter().all(u8::is_ascii_whitespace) => {}
                _ => {
                    return Err(self.malformed_at(pos, "content after the root element".to_string()))
                }
            }
        }
    }

    fn parse_root(&mut self, e: BytesStart<'a>, empty: bool) -> PResult<ModelDescription> {
        let attrs = self.attributes(&e)?;
        let find = |name: &[u8]| attrs.iter().find(|(k, _)| *k == name).map(|(_, v)| v);
        let version = find(b"fmiVersion")
            .ok_or_else(|| self.invalid("<fmiModelDescription> has no fmiVersion attribute"))?;
        if version.trim() != "2.0" {
            return Err(Fmi2Error::UnsupportedFmiVersion {
                found: version.to_string(),
            });
        }
        let required = |name: &[u8]| -> PResult<String> {
            find(name).map(|v| v.to_string()).ok_or_else(|| {
                self.invalid(format!(
                    "<fmiModelDescription> has no {} attribute",
                    lossy(name)
                ))
            })
        };
        let optional = |name: &[u8]| find(name).map(|v| v.to_string());
        let mut md = ModelDescription {
            fmi_version: version.trim().to_string(),
            model_name: required(b"modelName")?,
            guid: required(b"guid")?,
            description: optional(b"description"),
            author: optional(b"author"),
            version: optional(b"version"),
            copyright: optional(b"copyright"),
            license: optional(b"license"),
            generation_tool: optional(b"generationTool"),
            generation_date_and_time: optional(b"generationDateAndTime"),
            variable_naming_convention: match find(b"variableNamingConvention").map(|v| v.trim()) {
                None | Some("flat") => VariableNamingConvention::Flat,
                Some("structured") => VariableNamingConvention::Structured,
                Some(other) => {
                    return Err(self.invalid(format!(
                        "variableNamingConvention=\"{other}\" is neither flat nor structured"
                    )))
                }
            },
            number_of_event_indicators: match find(b"numberOfEventIndicators") {
                Some(v) => {
                    self.parse_number("fmiModelDescription", b"numberOfEventIndicators", v)?
                }
                None => 0,
            },
            co_simulation: None,
            model_exchange: None,
            unit_definitions: Vec::new(),
            type_definitions: Vec::new(),
            log_categories: Vec::new(),
            default_experiment: None,
            model_variables: Vec::new(),
            model_structure: ModelStructure::default(),
        };
        drop(attrs);
        self.check_known_attributes("fmiModelDescription", &e, ROOT_ATTRIBUTES)?;

        // Schema order and multiplicity of the root's children.
        let mut last_rank = 0;
        let mut seen: Vec<&[u8]> = Vec::new();
        self.children(empty, |p, child, child_empty| {
            let name = child.name();
            let name = name.as_ref();
            match ROOT_ORDER.iter().find(|(n, _)| *n == name) {
                Some(&(known, rank)) => {
                    if seen.contains(&known) {
                        p.schema_problem(format!(
                            "<{}> appears more than once in <fmiModelDescription>",
                            lossy(known)
                        ));
                    } else if rank < last_rank {
                        p.schema_problem(format!(
                            "<{}> is out of order: FMI 2.0 puts it before <{}>",
                            lossy(known),
                            lossy(seen.last().copied().unwrap_or_default())
                        ));
                    }
                    seen.push(known);
                    last_rank = last_rank.max(rank);
                }
                None => {
                    return p.skip_unknown("fmiModelDescription", &child, child_empty);
                }
            }
            p.parse_root_child(&mut md, child, child_empty)
        })?;

        if !seen.contains(&&b"ModelVariables"[..]) {
            return Err(self.invalid("<fmiModelDescription> has no <ModelVariables> element"));
        }
        if !seen.contains(&&b"ModelStructure"[..]) {
            return Err(self.invalid("<fmiModelDescription> has no <ModelStructure> element"));
        }
        Ok(md)
    }

    fn parse_root_child(
        &mut self,
        md: &mut ModelDescription,
        child: BytesStart<'a>,
        child_empty: bool,
    ) -> PResult<()> {
        match child.name().as_ref() {
            b"CoSimulation" => {
                self.sources.co_simulation = Some(self.element_pos);
                let (cs, files) = self.parse_co_simulation(&child, child_empty)?;
                md.co_simulation = Some(CoSimulation {
                    source_files: files,
                    ..cs
                });
            }
            b"ModelExchange" => {
                let (me, files) = self.parse_model_exchange(&child, child_empty)?;
                md.model_exchange = Some(ModelExchange {
                    source_files: files,
                    ..me
                });
            }
            b"UnitDefinitions" => {
                self.check_known_attributes("UnitDefinitions", &child, &[])?;
                self.children(child_empty, |p, unit, unit_empty| {
                    if unit.name().as_ref() == b"Unit" {
                        let u = p.parse_unit(&unit, unit_empty)?;
                        md.unit_definitions.push(u);
                        Ok(())
                    } else {
                        p.skip_unknown("UnitDefinitions", &unit, unit_empty)
                    }
                })?;
            }
            b"TypeDefinitions" => {
                self.check_known_attributes("TypeDefinitions", &child, &[])?;
                self.children(child_empty, |p, st, st_empty| {
                    if st.name().as_ref() == b"SimpleType" {
                        p.sources.type_definitions.push(p.element_pos);
                        let t = p.parse_simple_type(&st, st_empty)?;
                        md.type_definitions.push(t);
                        Ok(())
                    } else {
                        p.skip_unknown("TypeDefinitions", &st, st_empty)
                    }
                })?;
            }
            b"LogCategories" => {
                self.check_known_attributes("LogCategories", &child, &[])?;
                self.children(child_empty, |p, cat, cat_empty| {
                    if cat.name().as_ref() != b"Category" {
                        return p.skip_unknown("LogCategories", &cat, cat_empty);
                    }
                    let mut name = None;
                    let mut description = None;
                    for (k, v) in p.attributes(&cat)? {
                        match k {
                            b"name" => name = Some(v.into_owned()),
                            b"description" => description = Some(v.into_owned()),
                            _ => p.unknown_attribute("Category", k),
                        }
                    }
                    let name = name.ok_or_else(|| p.invalid("<Category> has no name attribute"))?;
                    md.log_categories.push(LogCategory { name, description });
                    p.skip(&cat, cat_empty)
                })?;
            }
            b"DefaultExperiment" => {
                self.sources.default_experiment = Some(self.element_pos);
                let mut de = DefaultExperiment::default();
                for (k, v) in self.attributes(&child)? {
                    let slot = match k {
                        b"startTime" => &mut de.start_time,
                        b"stopTime" => &mut de.stop_time,
                        b"tolerance" => &mut de.tolerance,
                        b"stepSize" => &mut de.step_size,
                        _ => {
                            self.unknown_attribute("DefaultExperiment", k);
                            continue;
                        }
                    };
                    *slot = Some(self.parse_number("DefaultExperiment", k, &v)?);
                }
                md.default_experiment = Some(de);
                self.skip(&child, child_empty)?;
            }
            b"ModelVariables" => {
                self.check_known_attributes("ModelVariables", &child, &[])?;
                self.children(child_empty, |p, sv, sv_empty| {
                    if sv.name().as_ref() == b"ScalarVariable" {
                        let offset = p.element_pos;
                        let (v, explicit_initial) = p.parse_scalar_variable(&sv, sv_empty)?;
                        p.sources.variables.push(VariableSource {
                            offset,
                            explicit_initial,
                        });
                        md.model_variables.push(v);
                        Ok(())
                    } else {
                        p.skip_unknown("ModelVariables", &sv, sv_empty)
                    }
                })?;
            }
            b"ModelStructure" => {
                self.sources.model_structure = self.element_pos;
                self.check_known_attributes("ModelStructure", &child, &[])?;
                self.parse_model_structure(&mut md.model_structure, child_empty)?;
            }
            // VendorAnnotations: free content.
            _ => self.skip(&child, child_empty)?,
        }
        Ok(())
    }

    fn parse_model_structure(&mut self, ms: &mut ModelStructure, empty: bool) -> PResult<()> {
        const ORDER: [&[u8]; 3] = [b"Outputs", b"Derivatives", b"InitialUnknowns"];
        let mut last_rank = 0;
        let mut seen = [false; 3];
        self.children(empty, |p, list, list_empty| {
            let name = list.name();
            let Some(rank) = ORDER.iter().position(|n| *n == name.as_ref()) else {
                return p.skip_unknown("ModelStructure", &list, list_empty);
            };
            let element = ["Outputs", "Derivatives", "InitialUnknowns"][rank];
            if seen[rank] {
                p.schema_problem(format!(
                    "<{element}> appears more than once in <ModelStructure>"
                ));
            } else if rank < last_rank {
                p.schema_problem(format!(
                    "<{element}> is out of order in <ModelStructure> (Outputs, Derivatives, \
                     InitialUnknowns)"
                ));
            }
            seen[rank] = true;
            last_rank = last_rank.max(rank);
            p.check_known_attributes(element, &list, &[])?;
            match rank {
                0 => p.sources.outputs_list = Some(p.element_pos),
                2 => p.sources.initial_unknowns_list = Some(p.element_pos),
                _ => {}
            }
            p.children(list_empty, |p, u, u_empty| {
                if u.name().as_ref() != b"Unknown" {
                    return p.skip_unknown(element, &u, u_empty);
                }
                let offset = p.element_pos;
                let unknown = p.parse_unknown(&u)?;
                let (target, offsets) = match rank {
                    0 => (&mut ms.outputs, &mut p.sources.outputs),
                    1 => (&mut ms.derivatives, &mut p.sources.derivatives),
                    _ => (&mut ms.initial_unknowns, &mut p.sources.initial_unknowns),
                };
                target.push(unknown);
                offsets.push(offset);
                p.skip(&u, u_empty)
            })
        })
    }

    fn parse_source_files(&mut self, element: &'static str, empty: bool) -> PResult<Vec<String>> {
        let mut files = Vec::new();
        self.children(empty, |p, child, child_empty| {
            if child.name().as_ref() != b"SourceFiles" {
                return p.skip_unknown(element, &child, child_empty);
            }
            p.check_known_attributes("SourceFiles", &child, &[])?;
            p.children(child_empty, |p, file, file_empty| {
                if file.name().as_ref() != b"File" {
                    return p.skip_unknown("SourceFiles", &file, file_empty);
                }
                let mut name = None;
                for (k, v) in p.attributes(&file)? {
                    match k {
                        b"name" => name = Some(v.into_owned()),
                        _ => p.unknown_attribute("File", k),
                    }
                }
                files.push(name.ok_or_else(|| p.invalid("<File> has no name attribute"))?);
                p.skip(&file, file_empty)
            })
        })?;
        Ok(files)
    }

    fn parse_co_simulation(
        &mut self,
        e: &BytesStart<'a>,
        empty: bool,
    ) -> PResult<(CoSimulation, Vec<String>)> {
        let mut cs = CoSimulation::default();
        let mut identifier = None;
        for (k, v) in self.attributes(e)? {
            let flag = match k {
                b"modelIdentifier" => {
                    identifier = Some(v.into_owned());
                    continue;
                }
                b"maxOutputDerivativeOrder" => {
                    cs.max_output_derivative_order = self.parse_number("CoSimulation", k, &v)?;
                    continue;
                }
                b"needsExecutionTool" => &mut cs.needs_execution_tool,
                b"canHandleVariableCommunicationStepSize" => {
                    &mut cs.can_handle_variable_communication_step_size
                }
                b"canInterpolateInputs" => &mut cs.can_interpolate_inputs,
                b"canRunAsynchronuously" => &mut cs.can_run_asynchronuously,
                b"canBeInstantiatedOnlyOncePerProcess" => {
                    &mut cs.can_be_instantiated_only_once_per_process
                }
                b"canNotUseMemoryManagementFunctions" => {
                    &mut cs.can_not_use_memory_management_functions
                }
                b"canGetAndSetFMUstate" => &mut cs.can_get_and_set_fmu_state,
                b"canSerializeFMUstate" => &mut cs.can_serialize_fmu_state,
                b"providesDirectionalDerivative" => &mut cs.provides_directional_derivative,
                _ => {
                    self.unknown_attribute("CoSimulation", k);
                    continue;
                }
            };
            *flag = self.parse_bool("CoSimulation", k, &v)?;
        }
        cs.model_identifier = self.model_identifier("CoSimulation", identifier)?;
        let files = self.parse_source_files("CoSimulation", empty)?;
        Ok((cs, files))
    }

    fn parse_model_exchange(
        &mut self,
        e: &BytesStart<'a>,
        empty: bool,
    ) -> PResult<(ModelExchange, Vec<String>)> {
        let mut me = ModelExchange::default();
        let mut identifier = None;
        for (k, v) in self.attributes(e)? {
            let flag = match k {
                b"modelIdentifier" => {
                    identifier = Some(v.into_owned());
                    continue;
                }
                b"needsExecutionTool" => &mut me.needs_execution_tool,
                b"completedIntegratorStepNotNeeded" => &mut me.completed_integrator_step_not_needed,
                b"canBeInstantiatedOnlyOncePerProcess" => {
                    &mut me.can_be_instantiated_only_once_per_process
                }
                b"canNotUseMemoryManagementFunctions" => {
                    &mut me.can_not_use_memory_management_functions
                }
                b"canGetAndSetFMUstate" => &mut me.can_get_and_set_fmu_state,
                b"canSerializeFMUstate" => &mut me.can_serialize_fmu_state,
                b"providesDirectionalDerivative" => &mut me.provides_directional_derivative,
                _ => {
                    self.unknown_attribute("ModelExchange", k);
                    continue;
                }
            };
            *flag = self.parse_bool("ModelExchange", k, &v)?;
        }
        me.model_identifier = self.model_identifier("ModelExchange", identifier)?;
        let files = self.parse_source_files("ModelExchange", empty)?;
        Ok((me, files))
    }

    /// The model identifier becomes a file name: it must be a plain,
    /// non-empty name so it cannot point elsewhere (`../x`, `/etc/x`).
    fn model_identifier(&self, element: &str, identifier: Option<String>) -> PResult<String> {
        let id = identifier
            .ok_or_else(|| self.invalid(format!("<{element}> has no modelIdentifier")))?;
        let valid = !id.is_empty()
            && id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
            && id != "."
            && id != "..";
        if !valid {
            return Err(self.invalid(format!(
                "<{element}> modelIdentifier=\"{id}\" is not a valid file name stem"
            )));
        }
        Ok(id)
    }

    fn parse_unit(&mut self, e: &BytesStart<'a>, empty: bool) -> PResult<Unit> {
        let mut name = None;
        for (k, v) in self.attributes(e)? {
            match k {
                b"name" => name = Some(v.into_owned()),
                _ => self.unknown_attribute("Unit", k),
            }
        }
        let name = name.ok_or_else(|| self.invalid("<Unit> has no name attribute"))?;
        let mut unit = Unit {
            name,
            base_unit: None,
            display_units: Vec::new(),
        };
        self.children(empty, |p, child, child_empty| {
            match child.name().as_ref() {
                b"BaseUnit" => {
                    let mut b = BaseUnit::default();
                    for (k, v) in p.attributes(&child)? {
                        let exp = match k {
                            b"kg" => &mut b.kg,
                            b"m" => &mut b.m,
                            b"s" => &mut b.s,
                            b"A" => &mut b.a,
                            b"K" => &mut b.k,
                            b"mol" => &mut b.mol,
                            b"cd" => &mut b.cd,
                            b"rad" => &mut b.rad,
                            b"factor" => {
                                b.factor = p.parse_number("BaseUnit", k, &v)?;
                                continue;
                            }
                            b"offset" => {
                                b.offset = p.parse_number("BaseUnit", k, &v)?;
                                continue;
                            }
                            _ => {
                                p.unknown_attribute("BaseUnit", k);
                                continue;
                            }
                        };
                        *exp = p.parse_number("BaseUnit", k, &v)?;
                    }
                    unit.base_unit = Some(b);
                }
                b"DisplayUnit" => {
                    let mut d = DisplayUnit {
                        name: String::new(),
                        factor: 1.0,
                        offset: 0.0,
                    };
                    let mut has_name = false;
                    for (k, v) in p.attributes(&child)? {
                        match k {
                            b"name" => {
                                d.name = v.into_owned();
                                has_name = true;
                            }
                            b"factor" => d.factor = p.parse_number("DisplayUnit", k, &v)?,
                            b"offset" => d.offset = p.parse_number("DisplayUnit", k, &v)?,
                            _ => p.unknown_attribute("DisplayUnit", k),
                        }
                    }
                    if !has_name {
                        return Err(p.invalid("<DisplayUnit> has no name attribute"));
                    }
                    unit.display_units.push(d);
                }
                other => p.unknown_element("Unit", other),
            }
            p.skip(&child, child_empty)
        })?;
        Ok(unit)
    }

    /// Parses one of the Real attributes shared by types and variables;
    /// `false` when `k` is not one of them.
    fn real_attribute(
        &self,
        element: &str,
        a: &mut RealAttributes,
        k: &[u8],
        v: Cow<'a, str>,
    ) -> PResult<bool> {
        match k {
            b"quantity" => a.quantity = Some(v.into_owned()),
            b"unit" => a.unit = Some(v.into_owned()),
            b"displayUnit" => a.display_unit = Some(v.into_owned()),
            b"relativeQuantity" => a.relative_quantity = self.parse_bool(element, k, &v)?,
            b"min" => a.min = Some(self.parse_number(element, k, &v)?),
            b"max" => a.max = Some(self.parse_number(element, k, &v)?),
            b"nominal" => a.nominal = Some(self.parse_number(element, k, &v)?),
            b"unbounded" => a.unbounded = self.parse_bool(element, k, &v)?,
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Parses one of the Integer attributes shared by types and variables;
    /// `false` when `k` is not one of them.
    fn integer_attribute(
        &self,
        element: &str,
        a: &mut IntegerAttributes,
        k: &[u8],
        v: Cow<'a, str>,
    ) -> PResult<bool> {
        match k {
            b"quantity" => a.quantity = Some(v.into_owned()),
            b"min" => a.min = Some(self.parse_number(element, k, &v)?),
            b"max" => a.max = Some(self.parse_number(element, k, &v)?),
            _ => return Ok(false),
        }
        Ok(true)
    }

    fn parse_simple_type(&mut self, e: &BytesStart<'a>, empty: bool) -> PResult<SimpleType> {
        let mut name = None;
        let mut description = None;
        for (k, v) in self.attributes(e)? {
            match k {
                b"name" => name = Some(v.into_owned()),
                b"description" => description = Some(v.into_owned()),
                _ => self.unknown_attribute("SimpleType", k),
            }
        }
        let name = name.ok_or_else(|| self.invalid("<SimpleType> has no name attribute"))?;
        let mut kind = None;
        self.children(empty, |p, child, child_empty| {
            let k = match child.name().as_ref() {
                b"Real" => {
                    let mut a = RealAttributes::default();
                    for (k, v) in p.attributes(&child)? {
                        if !p.real_attribute("Real", &mut a, k, v)? {
                            p.unknown_attribute("Real", k);
                        }
                    }
                    SimpleTypeKind::Real(a)
                }
                b"Integer" => {
                    let mut a = IntegerAttributes::default();
                    for (k, v) in p.attributes(&child)? {
                        if !p.integer_attribute("Integer", &mut a, k, v)? {
                            p.unknown_attribute("Integer", k);
                        }
                    }
                    SimpleTypeKind::Integer(a)
                }
                b"Boolean" => {
                    p.check_known_attributes("Boolean", &child, &[])?;
                    SimpleTypeKind::Boolean
                }
                b"String" => {
                    p.check_known_attributes("String", &child, &[])?;
                    SimpleTypeKind::String
                }
                b"Enumeration" => {
                    let mut quantity = None;
                    for (k, v) in p.attributes(&child)? {
                        match k {
                            b"quantity" => quantity = Some(v.into_owned()),
                            _ => p.unknown_attribute("Enumeration", k),
                        }
                    }
                    let mut items = Vec::new();
                    p.children(child_empty, |p, item, item_empty| {
                        if item.name().as_ref() != b"Item" {
                            return p.skip_unknown("Enumeration", &item, item_empty);
                        }
                        let mut name = None;
                        let mut value = None;
                        let mut description = None;
                        for (k, v) in p.attributes(&item)? {
                            match k {
                                b"name" => name = Some(v.into_owned()),
                                b"value" => value = Some(p.parse_number("Item", k, &v)?),
                                b"description" => description = Some(v.into_owned()),
                                _ => p.unknown_attribute("Item", k),
                            }
                        }
                        items.push(EnumerationItem {
                            name: name.ok_or_else(|| p.invalid("<Item> has no name attribute"))?,
                            value: value
                                .ok_or_else(|| p.invalid("<Item> has no value attribute"))?,
                            description,
                        });
                        p.skip(&item, item_empty)
                    })?;
                    kind = Some(SimpleTypeKind::Enumeration { quantity, items });
                    return Ok(());
                }
                _ => return p.skip_unknown("SimpleType", &child, child_empty),
            };
            kind = Some(k);
            p.skip(&child, child_empty)
        })?;
        let kind = kind.ok_or_else(|| {
            self.invalid(format!(
                "<SimpleType name=\"{name}\"> has no Real/Integer/Boolean/String/Enumeration element"
            ))
        })?;
        Ok(SimpleType {
            name,
            description,
            kind,
        })
    }

    /// One `<ScalarVariable>` and the `initial` it wrote.
    fn parse_scalar_variable(
        &mut self,
        e: &BytesStart<'a>,
        empty: bool,
    ) -> PResult<(ScalarVariable, Option<Initial>)> {
        let sv_pos = self.element_pos;
        let mut name = None;
        let mut vr = None;
        let mut description = None;
        let mut causality = None;
        let mut variability = None;
        let mut initial = None;
        let mut multiple_set = false;
        for (k, v) in self.attributes(e)? {
            match k {
                b"name" => name = Some(v.into_owned()),
                b"valueReference" => vr = Some(self.parse_number("ScalarVariable", k, &v)?),
                b"description" => description = Some(v.into_owned()),
                b"causality" => causality = Some(self.parse_keyword::<Causality>(&v)?),
                b"variability" => variability = Some(self.parse_keyword::<Variability>(&v)?),
                b"initial" => initial = Some(self.parse_keyword::<Initial>(&v)?),
                b"canHandleMultipleSetPerTimeInstant" => {
                    multiple_set = self.parse_bool("ScalarVariable", k, &v)?
                }
                _ => self.unknown_attribute("ScalarVariable", k),
            }
        }
        let name = name.ok_or_else(|| self.invalid("<ScalarVariable> has no name attribute"))?;
        let value_reference: u32 = vr.ok_or_else(|| {
            self.invalid(format!(
                "<ScalarVariable name=\"{name}\"> has no valueReference attribute"
            ))
        })?;

        let mut kind: Option<VariableKind> = None;
        let mut extra_type = false;
        let mut seen_annotations = false;
        self.children(empty, |p, child, child_empty| {
            let parsed = match child.name().as_ref() {
                b"Real" => Some(p.parse_real_variable(&child)?),
                b"Integer" => Some(p.parse_integer_variable(&child, false)?),
                b"Enumeration" => Some(p.parse_integer_variable(&child, true)?),
                b"Boolean" => {
                    let mut b = BooleanVariable::default();
                    for (k, v) in p.attributes(&child)? {
                        match k {
                            b"declaredType" => b.declared_type = Some(v.into_owned()),
                            b"start" => b.start = Some(p.parse_bool("Boolean", k, &v)?),
                            _ => p.unknown_attribute("Boolean", k),
                        }
                    }
                    Some(VariableKind::Boolean(b))
                }
                b"String" => {
                    let mut s = StringVariable::default();
                    for (k, v) in p.attributes(&child)? {
                        match k {
                            b"declaredType" => s.declared_type = Some(v.into_owned()),
                            b"start" => s.start = Some(v.into_owned()),
                            _ => p.unknown_attribute("String", k),
                        }
                    }
                    Some(VariableKind::String(s))
                }
                b"Annotations" => {
                    seen_annotations = true;
                    None
                }
                other => {
                    p.unknown_element("ScalarVariable", other);
                    None
                }
            };
            if let Some(parsed) = parsed {
                if kind.is_some() {
                    extra_type = true;
                } else if seen_annotations {
                    p.schema_problem(format!(
                        "the type element of variable '{name}' comes after its <Annotations>"
                    ));
                }
                kind = Some(parsed);
            }
            p.skip(&child, child_empty)
        })?;
        self.element_pos = sv_pos;
        if extra_type {
            return Err(self.invalid(format!("variable '{name}' has more than one type element")));
        }
        let kind = kind.ok_or_else(|| {
            self.invalid(format!(
                "variable '{name}' has no Real/Integer/Boolean/String/Enumeration element"
            ))
        })?;
        let is_real = matches!(kind, VariableKind::Real(_));
        let causality = causality.unwrap_or_default();
        let variability = variability.unwrap_or(if is_real {
            Variability::Continuous
        } else {
            Variability::Discrete
        });
        // An illegal combination keeps what was written (the checks reject
        // it); a legal one gets the standard's default for a missing or
        // disallowed `initial` (the checks report the disallowed one).
        let effective_initial = match initial_rule(causality, variability) {
            None => initial,
            Some((default, allowed)) => match initial {
                Some(i) if allowed.contains(&i) => Some(i),
                _ => default,
            },
        };
        Ok((
            ScalarVariable {
                name,
                value_reference,
                description,
                causality,
                variability,
                initial: effective_initial,
                can_handle_multiple_set_per_time_instant: multiple_set,
                kind,
            },
            initial,
        ))
    }

    fn parse_real_variable(&mut self, e: &BytesStart<'a>) -> PResult<VariableKind> {
        let mut r = RealVariable::default();
        for (k, v) in self.attributes(e)? {
            match k {
                b"declaredType" => r.declared_type = Some(v.into_owned()),
                b"start" => r.start = Some(self.parse_number("Real", k, &v)?),
                b"derivative" => r.derivative = Some(self.parse_number("Real", k, &v)?),
                b"reinit" => r.reinit = self.parse_bool("Real", k, &v)?,
                _ => {
                    if !self.real_attribute("Real", &mut r.attributes, k, v)? {
                        self.unknown_attribute("Real", k);
                    }
                }
            }
        }
        Ok(VariableKind::Real(r))
    }

    fn parse_integer_variable(
        &mut self,
        e: &BytesStart<'a>,
        enumeration: bool,
    ) -> PResult<VariableKind> {
        let element = if enumeration {
            "Enumeration"
        } else {
            "Integer"
        };
        let mut declared_type = None;
        let mut attributes = IntegerAttributes::default();
        let mut start = None;
        for (k, v) in self.attributes(e)? {
            match k {
                b"declaredType" => declared_type = Some(v.into_owned()),
                b"start" => start = Some(self.parse_number(element, k, &v)?),
                _ => {
                    if !self.integer_attribute(element, &mut attributes, k, v)? {
                        self.unknown_attribute(element, k);
                    }
                }
            }
        }
        if enumeration {
            let declared_type = declared_type
                .ok_or_else(|| self.invalid("<Enumeration> variable has no declaredType"))?;
            Ok(VariableKind::Enumeration(EnumerationVariable {
                declared_type,
                attributes,
                start,
            }))
        } else {
            Ok(VariableKind::Integer(IntegerVariable {
                declared_type,
                attributes,
                start,
            }))
        }
    }

    fn parse_unknown(&mut self, e: &BytesStart<'a>) -> PResult<Unknown> {
        let mut index = None;
        let mut dependencies = None;
        let mut kinds = None;
        for (k, v) in self.attributes(e)? {
            match k {
                b"index" => index = Some(self.parse_number("Unknown", k, &v)?),
                b"dependencies" => {
                    let list = v
                        .split_ascii_whitespace()
                        .map(|d| self.parse_number::<u32>("Unknown", k, d))
                        .collect::<PResult<Vec<u32>>>()?;
                    dependencies = Some(list);
                }
                b"dependenciesKind" => {
                    let list = v
                        .split_ascii_whitespace()
                        .map(|d| self.parse_keyword::<DependencyKind>(d))
                        .collect::<PResult<Vec<_>>>()?;
                    kinds = Some(list);
                }
                _ => self.unknown_attribute("Unknown", k),
            }
        }
        let index = index.ok_or_else(|| self.invalid("<Unknown> has no index attribute"))?;
        Ok(Unknown {
            index,
            dependencies,
            dependencies_kind: kinds,
        })
    }
}
